"""Record a JSON physics exchange between ArduSub's SITL firmware and our ardupilot-json plant,
for ``tests/data/ardusub_json_exchange.json`` (the round-trip fixture of tests/test_ardupilot.py).

    python tools/record_ardusub_json.py /path/to/ardusub tests/data/ardusub_json_exchange.json

It runs the plant (bluerov2-heavy at 1 m, moored until its thrusters first run, then free)
behind a tap on the firmware's JSON port and plays a ground station itself (sysid 255): it
waits for the EKF's position, arms in MANUAL and holds each MANUAL_CONTROL axis step for 0.5 s
of vehicle time. Kept: the first exchanges after boot and one a second while it boots (moored:
one still reply), and every exchange of the ``MOVING_FRAMES`` from the frame before the
release on (the vehicle moving under the firmware's thrust), so that a plant given the same
packets again must answer every one of them the same; and one exchange 0.4 s into each step
(the mixer's settled output), labelled with the ground station's command.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_hil.harness import ardusub_firmware as fw  # noqa: E402
from auv_hil.harness.ardusub_procs import end_process  # noqa: E402
from auv_hil.harness.ardusub_relay import JsonTap  # noqa: E402
from auv_hil.harness.procs import free_port, service_cmd, service_env  # noqa: E402
from auv_hil.link.wire import ardusub  # noqa: E402
from auv_hil.link.wire import dialect as d  # noqa: E402
from auv_hil.link.wire.codec import Codec  # noqa: E402

STEPS = [("neutral", {}), ("x+500", {"x": 500}), ("x-500", {"x": -500}), ("y+500", {"y": 500}),
         ("z900", {"z": 900}), ("z100", {"z": 100}), ("r+500", {"r": 500}),
         ("s+200", {"s": 200}), ("t+200", {"t": 200}), ("x+400,r+400", {"x": 400, "r": 400}),
         ("z1000,t+1000", {"z": 1000, "t": 1000})]
HOLD_S, PICK_S = 0.5, 0.4      # vehicle s per step; the exchange kept, into the step
MOVING_FRAMES = 480            # 0.4 s at 1200 Hz, contiguous from the release


def main(firmware: str, out: str, speedup: float = 2.0) -> None:
    fw_path = fw.check_firmware(firmware)
    with tempfile.TemporaryDirectory(prefix="auv-hil-rec-") as tmp:
        run = Path(tmp)
        inst = fw.free_instance()
        plant_port = free_port()
        tap = JsonTap(fw.JSON_PORT + 10 * inst, plant_port)
        tap.start()
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(0.05)
        codec = Codec(255, 190)
        procs = []
        try:
            procs.append(subprocess.Popen(service_cmd(
                "plant", "--profile", "ardupilot-json", "--scenario", "bluerov2-docking",
                "--listen", f"udp://127.0.0.1:{plant_port}", "--release", "thrust"),
                env=service_env()))
            time.sleep(8)    # the plant loads its kernel
            defaults = fw.defaults_file(run, 2)
            procs.append(subprocess.Popen(
                [str(fw_path), "--model", "JSON:127.0.0.1", "--speedup", str(speedup), "--home",
                 fw.HOME, "--defaults", str(defaults), "-I", str(inst), "-w", "--serial0",
                 f"udpclient:127.0.0.1:{gcs.getsockname()[1]}", "--serial1", "none",
                 "--serial2", "none"], cwd=run, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
            labels = _fly(gcs, codec, tap)
        finally:
            for p in reversed(procs):
                end_process(p)
            tap.close()
    ex = tap.exchanges
    first = _release_index(ex)
    keep = {i: "boot" for i in range(5)}
    keep.update({i: "booting" for i in range(0, first - 1, 1200)})
    for i in range(first - 1, min(first - 1 + MOVING_FRAMES, len(ex))):
        keep[i] = "moving"
    for label, idx in labels:     # the mixer's settled output of each step (its PWMs)
        keep[idx] = f"moving, {label}" if keep.get(idx) == "moving" else label
    rows = [{"label": keep[i], "servo": ex[i][0].hex(), "reply": ex[i][1].decode()}
            for i in sorted(keep) if i < len(ex)]
    Path(out).write_text(json.dumps({
        "about": "ArduSub SITL (ArduPilot 90700977c553, V4.7.0-dev, FRAME_CONFIG 2, JS gain "
                 "0.5) <-> auv-hil plant --profile ardupilot-json (bluerov2-heavy at 1 m, "
                 "--release thrust: moored while the firmware boots, then moving under its "
                 "thrust); recorded by tools/record_ardusub_json.py",
        "exchanges": rows}, indent=1) + "\n")
    print(f"{len(rows)} exchanges of {len(ex)} written to {out}")


def _release_index(ex: list[tuple[bytes, bytes]]) -> int:
    """The first exchange whose reply is no longer the moored one (the vehicle moves)."""
    still = ex[5][1].split(b'"imu"')[1]
    for i in range(5, len(ex)):
        if ex[i][1].split(b'"imu"')[1] != still:
            return i
    raise SystemExit("the vehicle never moved: no thrust reached the plant")


def _fly(gcs: socket.socket, codec: Codec, tap) -> list[tuple[str, int]]:
    """Arm after the first LOCAL_POSITION_NED, then the axis steps, each held HOLD_S of vehicle
    time; (label, index of the exchange PICK_S into the step, by the firmware's frame count)."""
    fw_addr, t_boot, have_pos, armed = None, 0.0, False, False
    starts: list[float] = []
    end = time.monotonic() + 240
    last_hb = 0.0

    def send(m) -> None:
        if fw_addr is not None:
            gcs.sendto(codec.pack(m), fw_addr)

    while time.monotonic() < end:
        gcs.settimeout(0.02)
        while True:   # drain: act on the newest vehicle time, not a backlog
            try:
                data, fw_addr = gcs.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                break
            gcs.settimeout(0.0)
            for m in codec.parse(data):
                if m.get_type() == "ATTITUDE":
                    t_boot = m.time_boot_ms / 1e3
                elif m.get_type() == "LOCAL_POSITION_NED":
                    have_pos = True
                elif m.get_type() == "HEARTBEAT" and m.type == d.MAV_TYPE_SUBMARINE:
                    armed = bool(m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
        if time.monotonic() - last_hb > 0.2:
            send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
            last_hb = time.monotonic()
        if not armed:
            if have_pos:
                send(d.MAVLink_command_long_message(1, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                                    0, 0, 0, 0, 0, 0))
                time.sleep(0.1)
            continue
        if not starts or t_boot >= starts[-1] + HOLD_S:
            if len(starts) == len(STEPS):
                break
            starts.append(t_boot)
        axes = {"x": 0, "y": 0, "z": 500, "r": 0, "s": 0, "t": 0, **STEPS[len(starts) - 1][1]}
        send(ardusub.manual_control(1, axes))
    else:
        raise SystemExit(f"timed out (position {have_pos}, armed {armed}, t {t_boot:.1f})")
    time.sleep(0.5)
    fcs = [int.from_bytes(a[4:8], "little") for a, _ in tap.exchanges]
    rate = int.from_bytes(tap.exchanges[-1][0][2:4], "little")
    out = []
    for (label, _), t0 in zip(STEPS, starts, strict=True):
        want = round((t0 + PICK_S) * rate)
        out.append((label, min(range(len(fcs)), key=lambda i: abs(fcs[i] - want))))
    return out


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
