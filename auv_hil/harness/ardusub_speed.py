"""How fast the ArduSub SITL firmware's loop runs on this machine: with its built-in physics
(``--model vectored_6dof``) and with our plant as its JSON physics (``plant --profile
ardupilot-json``), the two taken in turn in one call so that they see the same load.

The speed is vehicle time over wall time: the firmware's ``time_boot_ms`` (ATTITUDE,
SYSTEM_TIME) against the monotonic clock, after ``SETTLE_S`` of wall time (start-up, the first
parameters). The firmware and the physics share one CPU, as in ``auv-hil sitl`` (lockstep
hand-overs on one core cost no cross-core wake-up). No bridge flies: this is the ceiling of the
firmware loop itself; the bridge's own time does not count in vehicle time (the relay's gate).
A benchmark (``make bench``), not a test: its figures depend on the machine and its load.
"""

from __future__ import annotations

import os
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from auv_hil.harness.ardusub_firmware import (
    HOME,
    JSON_PORT,
    check_firmware,
    defaults_file,
    free_instance,
)
from auv_hil.harness.ardusub_procs import NotifySocket, end_process
from auv_hil.harness.procs import service_cmd, service_env
from auv_hil.link.wire import dialect as d

SETTLE_S = 3.0          # wall s left out at the start
SPEEDUP_ASKED = 200.0   # the firmware's --speedup: above any ceiling here, so the loop is the limit
PHYSICS = ("vectored_6dof", "json")
FRAME_HZ = 1200         # ArduSub's physics frame rate (its SITL asks for 1200 Hz)


def _vehicle_clock(sock: socket.socket, wall_s: float) -> list[tuple[float, float]]:
    """(wall s, vehicle s) of each ATTITUDE or SYSTEM_TIME received for ``wall_s``."""
    parser = d.MAVLink(None)
    parser.robust_parsing = True
    pts: list[tuple[float, float]] = []
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() in ("ATTITUDE", "SYSTEM_TIME"):
                pts.append((time.monotonic(), m.time_boot_ms / 1e3))
    return pts


def _cpu_s(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` so far (/proc/PID/stat)."""
    with open(f"/proc/{pid}/stat", "rb") as fh:
        f = fh.read().rsplit(b")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def firmware_speed(firmware: str, physics: str = "json", wall_s: float = 10.0,
                   scenario: str = "bluerov2-docking", speedup: float = SPEEDUP_ASKED) -> dict:
    """One run of the firmware for ``wall_s`` (s) with ``physics`` (``vectored_6dof``: its own;
    ``json``: our plant, released at once, on ``scenario``); its speed (vehicle s / wall s)
    after the first ``SETTLE_S``, and the plant's frame cost where there is one."""
    if physics not in PHYSICS:
        raise ValueError(f"physics must be one of {PHYSICS}, got {physics!r}")
    if not wall_s > SETTLE_S:
        raise ValueError(f"wall_s must exceed the {SETTLE_S:g} s settling time, got {wall_s}")
    fw = check_firmware(firmware)
    cpu = max(os.sched_getaffinity(0))
    pin = lambda: os.sched_setaffinity(0, {cpu})   # noqa: E731
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="auv-hil-speed-") as tmp:
        run = Path(tmp)
        notify = NotifySocket(run / "notify.sock")
        notify.start()
        try:
            inst = free_instance()
            # the parameters of auv-hil sitl's runs, for both physics (FRAME_CONFIG 2 and more)
            defaults = defaults_file(run, 2)
            if physics == "json":
                env = {**service_env(), "NOTIFY_SOCKET": str(run / "notify.sock")}
                plant = subprocess.Popen(service_cmd(
                    "plant", "--profile", "ardupilot-json", "--scenario", scenario, "--listen",
                    f"udp://127.0.0.1:{JSON_PORT + 10 * inst}", "--release", "start",
                    "--duration", "600", "--stats-json", str(run / "plant.json")),
                    env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, preexec_fn=pin)
                procs.append(plant)
                notify.wait_ready(plant, "plant", 180)
            model = "JSON:127.0.0.1" if physics == "json" else physics
            procs.append(subprocess.Popen([
                str(fw), "--model", model, "--speedup", f"{speedup:g}", "--home", HOME,
                "--defaults", str(defaults), "-I", str(inst), "-w", "--serial0",
                f"udpclient:127.0.0.1:{sock.getsockname()[1]}", "--serial1", "none",
                "--serial2", "none"], cwd=run, stdout=subprocess.DEVNULL,
                stderr=subprocess.STDOUT, preexec_fn=pin))
            early = _vehicle_clock(sock, SETTLE_S)
            cpu0 = [_cpu_s(p.pid) for p in procs]
            pts = _vehicle_clock(sock, wall_s - SETTLE_S)
            cpu = [_cpu_s(p.pid) - c for p, c in zip(procs, cpu0, strict=True)]
        finally:
            for p in reversed(procs):
                if p is procs[-1]:
                    p.kill()
                    p.wait(timeout=5)
                else:
                    end_process(p)
            notify.close()
            sock.close()
    if len(pts) < 2 or not early:
        raise RuntimeError(f"firmware speed ({physics}): only {len(early) + len(pts)} clock "
                           f"samples in {wall_s:g} s: the firmware did not run")
    start = early[-1]
    vehicle = pts[-1][1] - start[1]
    frames = vehicle * FRAME_HZ
    names = ["physics", "firmware"] if physics == "json" else ["firmware"]
    return {"physics": physics, "speedup": vehicle / (pts[-1][0] - start[0]),
            "wall_s": pts[-1][0] - start[0], "vehicle_s": vehicle,
            "cpu_us_per_frame": {k: v / frames * 1e6 for k, v in zip(names, cpu, strict=True)}}


def compare_speeds(firmware: str, rounds: int = 2, wall_s: float = 10.0) -> dict:
    """Built-in and JSON physics in turn, ``rounds`` times (the load changes slowly: the two
    of one round see about the same), each round's ratio json / built-in, and the load."""
    rows = []
    for _ in range(rounds):
        b = firmware_speed(firmware, "vectored_6dof", wall_s)
        j = firmware_speed(firmware, "json", wall_s)
        rows.append({"builtin": b["speedup"], "json": j["speedup"],
                     "ratio": j["speedup"] / b["speedup"],
                     "cpu_us_per_frame": {"builtin": b["cpu_us_per_frame"]["firmware"],
                                          **{f"json_{k}": v for k, v in
                                             j["cpu_us_per_frame"].items()}}})
    return {"rounds": rows, "loadavg": os.getloadavg(),
            "json_min": min(r["json"] for r in rows),
            "ratio_min": min(r["ratio"] for r in rows)}
