"""A ground station streaming a moving target to the real-time services, as an operator's
mission software does: ``plant --clock realtime`` and ``bridge --gcs``, with a pymavlink
station sending SET_POSITION_TARGET_LOCAL_NED (positions, or positions and velocity) at a
rate, for a dock drifting in a straight line.

The dock's true motion is known in the vehicle's clock: the plant writes its ``--ready-file``
with the wall clock (``time.time()``) at the instant its clock starts, vehicle time 0, and the
station reads the wall clock as the dock starts moving. Both are one machine's wall clock,
each read within microseconds of its event, so the dock's start in vehicle time is their
difference (a step of the wall clock in the 2 s between them would shift it). (Until 2026-12-23 the
offset came from the least-delayed of the plant's ``--gcs`` ODOMETRY, stamped by the kernel as
it arrived. Its least delay is the plant's own send after the physics step, about 0.2 ms, so
the judged dock started that much early, and the vehicle looked 0.05 mm behind at 0.22 m/s.)
The result is judged as the tracking campaign judges (``auv_hil.offline.tracking``): the RMS
position error against the dock's motion from ``follow_from_s`` to the end of the motion, and
the still dock after it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, service_cmd, service_env

SCENARIO = """
name = "stream"
vehicle = "naminow-d"
duration_s = {duration}
Ts = 0.1
physics_rate_hz = 100.0
origin_depth = 10.0
seed = 3

[[reference]]
t = 0.0
eta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[current]
kind = "constant"
velocity = [0.1, 0.05, 0.0]

[ins]
sigma = [1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]
"""

LEAD_IN_S = 2.0         # s of the plant's clock before the dock starts moving


def run_stream(rate_hz: float, velocity=(0.2, 0.1, 0.02), move_s: float = 25.0,
               follow_from_s: float = 15.0, settle_s: float = 8.0,
               controller: str = "mpc1-robust", give_velocity: bool = False,
               workdir: str | Path | None = None, nan_after: bool = False) -> dict:
    """Stream the dock (from the origin at ``velocity`` m/s NED for ``move_s`` s, then still)
    at ``rate_hz`` to a real-time plant and bridge; the judgement and the bridge's counters.
    ``nan_after``: one target with a NaN x after the stream, which must be refused while the
    vehicle holds the dock. Also counted: the target reports (POSITION_TARGET_LOCAL_NED) the
    station got back, and the bridge's system id from its heartbeat."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from auv_hil.link.wire import dialect as d

    v = np.asarray(velocity, float)
    ignore = (d.POSITION_TARGET_TYPEMASK_AX_IGNORE | d.POSITION_TARGET_TYPEMASK_AY_IGNORE
              | d.POSITION_TARGET_TYPEMASK_AZ_IGNORE | d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    if not give_velocity:
        ignore |= (d.POSITION_TARGET_TYPEMASK_VX_IGNORE | d.POSITION_TARGET_TYPEMASK_VY_IGNORE
                   | d.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
    tmp = tempfile.TemporaryDirectory(prefix="auv-hil-stream-") if workdir is None else None
    wd = Path(tmp.name if tmp is not None else workdir)
    sc = wd / "stream.toml"
    sc.write_text(SCENARIO.format(duration=repr(float(move_s + settle_s + 5.0))))
    gport, url = free_port(), f"udp://127.0.0.1:{free_port()}"
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", dialect="common",
                                     source_system=255, source_component=190)
    ready = wd / "plant.ready"
    ready.unlink(missing_ok=True)
    env = service_env()
    plant = subprocess.Popen(service_cmd(
        "plant", "--scenario", str(sc), "--clock", "realtime", "--listen", url, "--stats-json",
        str(wd / "plant.json"), "--record", str(wd / "rec.npz"), "--ready-file", str(ready)),
        env=env, stderr=subprocess.DEVNULL)
    bridge = subprocess.Popen(service_cmd(
        "bridge", "--controller", controller, "--connect", url, "--scenario", str(sc), "--clock",
        "realtime", "--gcs", f"udp://127.0.0.1:{gport}", "--stats-json",
        str(wd / "bridge.json")), env=env, stderr=subprocess.DEVNULL)
    echoes = 0
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=180)
        if hb is None:
            raise ServiceError("stream: the bridge never sent its heartbeat")
        gcs.mav.heartbeat_send(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        clock_start = _clock_start(ready, {"plant": plant, "bridge": bridge},
                                   time.monotonic() + 60.0)
        # the vehicle holds the still dock first, and the bridge's TIMESYNC clock has samples
        time.sleep(max(0.0, clock_start + LEAD_IN_S - time.time()))
        w0, w0_wall, k = time.monotonic(), time.time(), 0
        boot = w0 - 1.0        # the station's boot, for time_boot_ms
        while (tw := time.monotonic() - w0) <= move_s + 1.0:
            p = v * min(tw, move_s)
            vel = v if tw < move_s else np.zeros(3)
            gcs.mav.set_position_target_local_ned_send(
                round((time.monotonic() - boot) * 1e3), 1, 0, d.MAV_FRAME_LOCAL_NED, ignore,
                *p, *vel, 0, 0, 0, 0.0, 0.0)
            k += 1
            while (e := gcs.recv_match(blocking=False)) is not None:
                echoes += e.get_type() == "POSITION_TARGET_LOCAL_NED"
            time.sleep(max(0.0, w0 + k / rate_hz - time.monotonic()))
        if nan_after:
            p = v * move_s
            gcs.mav.set_position_target_local_ned_send(
                round((time.monotonic() - boot) * 1e3), 1, 0, d.MAV_FRAME_LOCAL_NED, ignore,
                float("nan"), p[1], p[2], 0, 0, 0, 0, 0, 0, 0.0, 0.0)
        if plant.wait(timeout=120) != 0:
            raise ServiceError("stream: the plant failed")
    finally:
        bridge.send_signal(signal.SIGTERM)
        try:
            bridge.wait(timeout=20)
        except subprocess.TimeoutExpired:
            bridge.kill()
        if plant.poll() is None:
            plant.kill()
        gcs.close()
    rec = np.load(wd / "rec.npz")
    t, x = rec["t"], rec["x"]
    ok = np.isfinite(x[:, 0])
    t, x = t[ok], x[ok]
    t0 = w0_wall - clock_start      # the dock starts moving at this vehicle time
    s = np.clip(t - t0, 0.0, move_s)
    dev = x[:, :3] - np.outer(s, v)
    err = np.linalg.norm(dev, axis=1)
    speed = float(np.linalg.norm(v))
    # + ahead of the dock along its motion, - behind (0 for a dock that does not move)
    along = dev @ (v / speed) if speed > 0 else np.zeros(len(dev))
    following = (t - t0 >= follow_from_s) & (t - t0 <= move_s)
    still = t - t0 >= move_s + settle_s - 3.0
    b = json.loads((wd / "bridge.json").read_text())
    out = {"rate_hz": rate_hz, "velocity_given": give_velocity, "targets_sent": k,
           "target_reports": echoes, "bridge_sysid": hb.get_srcSystem(),
           "failsafe_events": json.loads((wd / "plant.json").read_text())["failsafe_events"],
           "rms_pos_mm": float(np.sqrt(np.mean(err[following] ** 2)) * 1e3),
           "peak_pos_mm": float(err.max() * 1e3),
           "along_mm": float(along[following].mean() * 1e3),
           "still_pos_mm": float(err[still].mean() * 1e3) if still.any() else None,
           "peak_tilt_rad": float(np.abs(x[:, 3:5]).max()),
           "targets_accepted": b.get("operator_targets_accepted"),
           "refused_by_reason": b.get("operator_refused_by_reason"),
           "deadline_misses": b.get("deadline_misses")}
    if tmp is not None:
        tmp.cleanup()
    return out


def _clock_start(ready: Path, services: dict[str, subprocess.Popen], deadline: float) -> float:
    """The wall time (s, ``time.time()``) the plant's clock started, from its ready file (taken
    once its line is whole: the plant writes it with a newline), waited for until the
    monotonic ``deadline``; a service that exits first is named."""
    while True:
        text = ready.read_text() if ready.exists() else ""
        if text.endswith("\n"):
            return float(text)
        for name, proc in services.items():
            if proc.poll() is not None:
                raise ServiceError(f"stream: the {name} exited ({proc.returncode}) before the "
                                   "plant's clock started")
        if time.monotonic() > deadline:
            raise ServiceError("stream: the plant's clock never started (no ready file)")
        time.sleep(0.01)
