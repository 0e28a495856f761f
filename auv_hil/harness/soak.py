"""Load and soak (``auv-hil soak``): N vehicle/controller pairs as Zenoh clients of one router.

Every service is a separate process and a client of one ``auv-hil zenoh-router`` on loopback, as
a multi-host deployment runs them (pair i: vehicle sysid i + 1, keys ``auv/<sysid>/mavlink/*``,
INS 50 Hz, controller at 10 Hz, real time). Optionally the router is killed (SIGKILL) and
restarted mid-run. Reports per pair the commands sent, received and lost, latency p50/p99, deadline
misses, failsafe events and each service's resident memory at start and end.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, service_cmd, service_env


def rss_kib(pid: int) -> int | None:
    """Resident set size of a process (KiB), from /proc; None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(service_cmd(*args), env=service_env(), stderr=subprocess.DEVNULL)


def run_soak(pairs: int = 8, duration: float = 20.0, router_restart_at: float | None = None,
             controller: str = "mpc1-robust", scenario: str = "max-current") -> dict:
    """Run the soak; returns the report (see module docstring)."""
    rport = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{rport}"
    url = f"zenoh://127.0.0.1:{rport}"
    with tempfile.TemporaryDirectory(prefix="auv-hil-soak-") as tmp:
        d = Path(tmp)
        router = _spawn("zenoh-router", "--listen", endpoint)
        time.sleep(1.0)
        plants, bridges = [], []
        for i in range(pairs):
            sysid = str(i + 1)
            plants.append(_spawn("plant", "--scenario", scenario, "--clock", "realtime",
                                 "--listen", url, "--zenoh-connect", endpoint, "--sysid", sysid,
                                 "--duration", str(duration), "--stats-json",
                                 str(d / f"plant{i}.json"), "--ready-file",
                                 str(d / f"ready{i}")))
            bridges.append(_spawn("bridge", "--controller", controller, "--connect", url,
                                  "--zenoh-connect", endpoint, "--target-system", sysid,
                                  "--scenario", scenario, "--clock", "realtime", "--stats-json",
                                  str(d / f"bridge{i}.json")))
        deadline = time.monotonic() + 120.0
        while not all((d / f"ready{i}").exists() for i in range(pairs)):
            if time.monotonic() > deadline or any(p.poll() is not None for p in plants):
                raise ServiceError("soak: not every pair started")
            time.sleep(0.1)
        t0 = time.monotonic()                              # every vehicle's clock runs
        time.sleep(min(3.0, duration / 4))
        procs = [q for pair in zip(plants, bridges, strict=True) for q in pair]
        mem0 = [rss_kib(q.pid) for q in procs]
        mem1 = list(mem0)          # the last reading of each service before it stopped
        restarted = False
        while any(p.poll() is None for p in plants):
            if time.monotonic() - t0 > duration + 120:
                raise ServiceError("soak: the vehicles did not finish")
            if (router_restart_at is not None and not restarted
                    and time.monotonic() - t0 >= router_restart_at):
                router.send_signal(signal.SIGKILL)
                router.wait()
                time.sleep(1.0)
                router = _spawn("zenoh-router", "--listen", endpoint)
                restarted = True
            for j, q in enumerate(procs):
                if q.poll() is None and (r := rss_kib(q.pid)) is not None:
                    mem1[j] = r
            time.sleep(0.2)
        codes = [p.wait(timeout=duration + 120) for p in plants]
        for b in bridges:
            b.send_signal(signal.SIGTERM)
        hung = 0
        for b in bridges:   # stats are written before the link closes; a hang still ends
            try:
                b.wait(timeout=30)
            except subprocess.TimeoutExpired:
                b.kill()
                b.wait()
                hung += 1
        router.send_signal(signal.SIGTERM)
        router.wait(timeout=30)
        out = []
        for i in range(pairs):
            ps = json.loads((d / f"plant{i}.json").read_text())
            bs = json.loads((d / f"bridge{i}.json").read_text())
            sent = bs["cmds_sent"]
            out.append({"sysid": i + 1, "plant_exit": codes[i], "cmds_sent": sent,
                        "cmds_received": ps["cmds_received"],
                        "cmds_lost": max(0, sent - ps["cmds_received"]),
                        "latency_ms": ps["rx_latency_ms"], "deadline_misses":
                        bs["deadline_misses"], "failsafe_events": ps["failsafe_events"],
                        "failsafe_periods": ps["failsafe_periods"],
                        "rss_kib": {"plant": [mem0[2 * i], mem1[2 * i]],
                                    "bridge": [mem0[2 * i + 1], mem1[2 * i + 1]]}})
    return {"pairs": pairs, "duration_s": duration, "router_restart_at": router_restart_at,
            "controller": controller, "bridges_hung_on_exit": hung, "per_pair": out}


def memory_growth(report: dict) -> float:
    """Largest relative RSS growth over all services between the two probes."""
    g = 0.0
    for p in report["per_pair"]:
        for a, b in p["rss_kib"].values():
            if a and b:
                g = max(g, b / a - 1.0)
    return g
