"""Load and soak (``auv-hil soak``): N vehicle/controller pairs as Zenoh clients of one router.

Every service is a separate process and a client of one ``auv-hil zenoh-router`` on loopback, as
a multi-host deployment runs them (pair i: vehicle sysid i + 1, keys ``auv/<sysid>/mavlink/*``,
INS 50 Hz, controller at 10 Hz, real time). Optionally the router is killed (SIGKILL) and
restarted mid-run. Reports per pair the commands sent, received and lost, latency p50/p99, deadline
misses, failsafe events and each service's resident memory at start and end.
"""

from __future__ import annotations

import json
import os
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


def cpu_s(pid: int) -> float | None:
    """CPU time (user + system, s) a process has used, from /proc; None if it is gone."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def mem_available_mib() -> float:
    """MemAvailable of the machine (MiB)."""
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class _Procs(list):
    """The soak's processes: whatever is still running when the soak ends, also on an error,
    is killed."""

    def spawn(self, *args: str) -> subprocess.Popen:
        p = subprocess.Popen(service_cmd(*args), env=service_env(), stderr=subprocess.DEVNULL)
        self.append(p)
        return p

    def end_all(self) -> None:
        for p in self:
            if p.poll() is None:
                p.kill()
        for p in self:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass


def run_soak(pairs: int = 8, duration: float = 20.0, router_restart_at: float | None = None,
             controller: str = "mpc1-robust", scenario: str = "max-current") -> dict:
    """Run the soak; returns the report (see module docstring)."""
    rport = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{rport}"
    url = f"zenoh://127.0.0.1:{rport}"
    live = _Procs()
    with tempfile.TemporaryDirectory(prefix="auv-hil-soak-") as tmp:
        try:
            return _soak(Path(tmp), live, pairs, duration, router_restart_at, controller,
                         scenario, endpoint, url)
        finally:
            live.end_all()


def _soak(d: Path, live: _Procs, pairs: int, duration: float, router_restart_at: float | None,
          controller: str, scenario: str, endpoint: str, url: str) -> dict:
    router = live.spawn("zenoh-router", "--listen", endpoint)
    time.sleep(1.0)
    plants, bridges = [], []
    for i in range(pairs):
        sysid = str(i + 1)
        plants.append(live.spawn(
            "plant", "--scenario", scenario, "--clock", "realtime", "--listen", url,
            "--zenoh-connect", endpoint, "--sysid", sysid, "--duration", str(duration),
            "--stats-json", str(d / f"plant{i}.json"), "--ready-file", str(d / f"ready{i}")))
        bridges.append(live.spawn(
            "bridge", "--controller", controller, "--connect", url, "--zenoh-connect", endpoint,
            "--target-system", sysid, "--scenario", scenario, "--clock", "realtime",
            "--stats-json", str(d / f"bridge{i}.json")))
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
    cpu0 = [cpu_s(q.pid) for q in procs]
    cpu1 = list(cpu0)
    router_cpu = [cpu_s(router.pid), cpu_s(router.pid)]
    t_cpu0 = t_cpu1 = time.monotonic()
    mem_free_min = mem_available_mib()
    restarted = False
    while any(p.poll() is None for p in plants):
        if time.monotonic() - t0 > duration + 120:
            raise ServiceError("soak: the vehicles did not finish")
        if (router_restart_at is not None and not restarted
                and time.monotonic() - t0 >= router_restart_at):
            router.send_signal(signal.SIGKILL)
            router.wait()
            time.sleep(1.0)
            router = live.spawn("zenoh-router", "--listen", endpoint)
            restarted = True
        for j, q in enumerate(procs):
            if q.poll() is None and (r := rss_kib(q.pid)) is not None:
                mem1[j] = r
            if q.poll() is None and (c := cpu_s(q.pid)) is not None:
                cpu1[j], t_cpu1 = c, time.monotonic()
        if not restarted and (c := cpu_s(router.pid)) is not None:
            router_cpu[1] = c
        mem_free_min = min(mem_free_min, mem_available_mib())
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
        if not ((d / f"plant{i}.json").exists() and (d / f"bridge{i}.json").exists()):
            out.append({"sysid": i + 1, "plant_exit": codes[i], "cmds_sent": 0,
                        "cmds_received": 0, "cmds_lost": 0, "latency_ms": None,
                        "deadline_misses": 0, "failsafe_events": 0, "failsafe_periods": [],
                        "rss_kib": {}, "error": "no stats written"})
            continue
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
    span = max(t_cpu1 - t_cpu0, 1e-9)
    ncpu = len(os.sched_getaffinity(0))
    services_cpu = sum((b or 0.0) - (a or 0.0) for a, b in zip(cpu0, cpu1, strict=True))
    return {"pairs": pairs, "duration_s": duration, "router_restart_at": router_restart_at,
        "controller": controller, "bridges_hung_on_exit": hung, "per_pair": out,
        "load": {"cpus": ncpu, "services_cpu_share": services_cpu / span / ncpu,
                 "router_core_share": ((router_cpu[1] or 0) - (router_cpu[0] or 0)) / span,
                 "services_rss_mib": sum(m or 0 for m in mem1) / 1024,
                 "mem_available_min_mib": mem_free_min}}


def healthy(report: dict) -> bool:
    """Every pair ran with zero deadline misses, zero lost commands and no failsafe."""
    return all(q["deadline_misses"] == 0 and q["cmds_lost"] == 0 and q["failsafe_events"] == 0
               and q["plant_exit"] == 0 for q in report["per_pair"])


def limiting_factor(report: dict) -> str:
    """What ran out in a soak: the CPUs (services near all of them), the router (near a core
    of its own), memory (little left), or none of these measurably."""
    load = report["load"]
    if load["mem_available_min_mib"] < 512:
        return "memory"
    if load["router_core_share"] >= 0.8:
        return "router"
    if load["services_cpu_share"] >= 0.8:
        return "cpu"
    return "none measured (timing: the services ran late before a resource was exhausted)"


def find_max_pairs(duration: float = 60.0, start: int = 2, step: int = 2,
                   limit: int = 64) -> dict:
    """Soak runs of ``start``, ``start + step``, ... pairs until one is not :func:`healthy`;
    the largest healthy count, what limited the first failing run, and every run's load."""
    runs, best = [], 0
    for n in range(start, limit + 1, step):
        try:
            r = run_soak(n, duration)
        except ServiceError as exc:
            runs.append({"pairs": n, "healthy": False, "error": str(exc)})
            break
        ok = healthy(r)
        runs.append({"pairs": n, "healthy": ok, "load": r["load"],
                     "deadline_misses": sum(q["deadline_misses"] for q in r["per_pair"]),
                     "cmds_lost": sum(q["cmds_lost"] for q in r["per_pair"]),
                     "failsafes": sum(q["failsafe_events"] for q in r["per_pair"])})
        if not ok:
            runs[-1]["limit"] = limiting_factor(r)
            break
        best = n
    return {"max_healthy_pairs": best, "duration_s": duration, "runs": runs,
            "limited_by": runs[-1].get("limit") or runs[-1].get("error")}


def memory_growth(report: dict) -> float:
    """Largest relative RSS growth over all services between the two probes."""
    g = 0.0
    for p in report["per_pair"]:
        for a, b in p["rss_kib"].values():
            if a and b:
                g = max(g, b / a - 1.0)
    return g
