"""Resident memory of a plant and a bridge over a long real-time run (issue 18, item 11).

Starts ``auv-hil plant`` and ``auv-hil bridge`` on loopback UDP (real time, the BlueROV2 docking
scenario: Ts 0.02 s, 50 Hz), both with ``--record``, and prints every ``--every`` seconds the
VmRSS of each (KiB, from /proc) as one CSV line: elapsed s, plant KiB, bridge KiB. At the end:
the growth of each after warm-up (the first ``--warmup`` s), and the services' stats.

    .venv/bin/python tools/rss_run.py --duration 1800 --every 30 --out /tmp/rss
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.harness.soak import rss_kib


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1800.0, help="s of vehicle time")
    ap.add_argument("--every", type=float, default=30.0, help="s between samples")
    ap.add_argument("--warmup", type=float, default=120.0, help="s left out of the growth")
    ap.add_argument("--scenario", default="bluerov2-docking")
    ap.add_argument("--controller", default="mpc1-robust")
    ap.add_argument("--out", default="/tmp/auv-hil-rss", help="directory for stats and records")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    url = f"udp://127.0.0.1:{free_port()}"
    ready = out / "ready"
    ready.unlink(missing_ok=True)
    env = service_env()
    plant = subprocess.Popen(service_cmd(
        "plant", "--scenario", a.scenario, "--clock", "realtime", "--listen", url,
        "--duration", str(a.duration), "--stats-json", str(out / "plant.json"),
        "--record", str(out / "plant.npz"), "--ready-file", str(ready)), env=env)
    bridge = subprocess.Popen(service_cmd(
        "bridge", "--controller", a.controller, "--connect", url, "--scenario", a.scenario,
        "--clock", "realtime", "--stats-json", str(out / "bridge.json"),
        "--record", str(out / "bridge.npz")), env=env)
    while not ready.exists():
        if plant.poll() is not None:
            print("plant ended before its clock started", file=sys.stderr)
            bridge.kill()
            return 1
        time.sleep(0.2)
    t0 = time.monotonic()
    rows = []
    print("elapsed_s,plant_kib,bridge_kib", flush=True)
    while plant.poll() is None:
        row = (round(time.monotonic() - t0), rss_kib(plant.pid), rss_kib(bridge.pid))
        if row[1] is None:
            break
        rows.append(row)
        print(",".join(str(v) for v in row), flush=True)
        time.sleep(max(0.0, t0 + len(rows) * a.every - time.monotonic()))
    plant.wait()
    bridge.send_signal(signal.SIGTERM)
    bridge.wait(timeout=60)
    after = [r for r in rows if r[0] >= a.warmup]
    report = {"samples": rows, "warmup_s": a.warmup}
    if after:
        for i, name in ((1, "plant"), (2, "bridge")):
            vals = [r[i] for r in after if r[i] is not None]
            report[name] = {"after_warmup_min_kib": min(vals), "after_warmup_max_kib": max(vals),
                            "spread_kib": max(vals) - min(vals),
                            "last_minus_first_kib": vals[-1] - vals[0]}
            print(f"{name}: RSS after {a.warmup:.0f} s from {vals[0]} to {vals[-1]} KiB, "
                  f"min {min(vals)}, max {max(vals)}, spread {max(vals) - min(vals)} KiB")
    for name in ("plant", "bridge"):
        p = out / f"{name}.json"
        if p.exists():
            report[f"{name}_stats"] = json.loads(p.read_text())
    (out / "rss.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
