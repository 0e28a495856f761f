"""A ground station streaming a moving target to the real-time services, as an operator's
mission software does: ``plant --clock realtime`` and ``bridge --gcs``, with a pymavlink
station sending SET_POSITION_TARGET_LOCAL_NED (positions, or positions and velocity) at a
rate, for a dock drifting in a straight line.

The dock's true motion is known in the vehicle's clock: a second station socket takes the
plant's ``--gcs`` ODOMETRY (stamped in vehicle time), whose least-delayed sample gives the
offset between the wall clock and the vehicle's. A thread of its own reads that socket, each
datagram stamped by the kernel when it arrived (read from the station's send loop, every
sample would wait for the loop, and the least wait would be the loop's phase). States stamped
t = 0, which the plant sends while it waits for the bridge, before its clock runs, are not
samples: taken as such, they made the judged dock start about 4 ms late, an apparent lead of
the vehicle of 0.9 mm at 0.22 m/s. The result is judged as the tracking campaign judges
(``auv_hil.offline.tracking``): the RMS position error against the dock's motion from
``follow_from_s`` to the end of the motion, and the still dock after it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.link.transport.udp import UdpTransport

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
    gport, tport, url = free_port(), free_port(), f"udp://127.0.0.1:{free_port()}"
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", dialect="common",
                                     source_system=255, source_component=190)
    truth = UdpTransport("127.0.0.1", tport, listen=True)
    kernel = truth.stamp_arrivals()
    env = service_env()
    plant = subprocess.Popen(service_cmd(
        "plant", "--scenario", str(sc), "--clock", "realtime", "--listen", url, "--stats-json",
        str(wd / "plant.json"), "--record", str(wd / "rec.npz"), "--gcs",
        f"udp://127.0.0.1:{tport}"), env=env, stderr=subprocess.DEVNULL)
    bridge = subprocess.Popen(service_cmd(
        "bridge", "--controller", controller, "--connect", url, "--scenario", str(sc), "--clock",
        "realtime", "--gcs", f"udp://127.0.0.1:{gport}", "--stats-json",
        str(wd / "bridge.json")), env=env, stderr=subprocess.DEVNULL)
    offsets: list[float] = []
    reader_failed: list[BaseException] = []
    done = threading.Event()

    def read_truth() -> None:      # each ODOMETRY stamped as it arrived (wall - vehicle, s)
        try:
            _read_truth()
        except Exception as exc:   # said by the main thread, not lost with this one
            reader_failed.append(exc)

    def _read_truth() -> None:
        parser = d.MAVLink(None)
        parser.robust_parsing = True
        while not done.is_set():
            got = truth.recv_many(0.2, 64)
            mono, wall = time.monotonic(), time.time()
            for i, (data, _src) in enumerate(got):
                arrived = mono - (wall - truth.arrivals[i]) if kernel else mono
                for o in parser.parse_buffer(data) or []:
                    # time_usec 0: sent while the plant waits for the bridge, its clock not run
                    if o.get_type() == "ODOMETRY" and o.time_usec > 0:
                        offsets.append(arrived - o.time_usec / 1e6)

    reader = threading.Thread(target=read_truth, name="stream-truth", daemon=True)
    echoes = 0
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=180)
        if hb is None:
            raise ServiceError("stream: the bridge never sent its heartbeat")
        gcs.mav.heartbeat_send(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        reader.start()
        end = time.monotonic() + 60.0
        while len(offsets) < 20:
            if reader_failed:
                raise ServiceError(f"stream: reading the plant's ODOMETRY failed: "
                                   f"{reader_failed[0]!r}")
            if time.monotonic() > end:
                raise ServiceError("stream: the plant sends no ODOMETRY to the station")
            time.sleep(0.01)
        w0, k = time.monotonic(), 0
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
        done.set()
        if reader.is_alive():
            reader.join(timeout=2.0)
        bridge.send_signal(signal.SIGTERM)
        try:
            bridge.wait(timeout=20)
        except subprocess.TimeoutExpired:
            bridge.kill()
        if plant.poll() is None:
            plant.kill()
        gcs.close()
        truth.close()
    rec = np.load(wd / "rec.npz")
    t, x = rec["t"], rec["x"]
    ok = np.isfinite(x[:, 0])
    t, x = t[ok], x[ok]
    t0 = w0 - min(offsets)          # the dock starts moving at this vehicle time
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
