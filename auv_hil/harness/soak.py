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
from typing import TYPE_CHECKING

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.service.progress import bar

if TYPE_CHECKING:
    from tqdm import tqdm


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
             controller: str = "mpc1-robust", scenario: str = "max-current",
             progress: bool = False) -> dict:
    """Run the soak; returns the report (see module docstring). ``progress``: a bar of the
    vehicles' seconds run, with its ETA, on stderr."""
    rport = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{rport}"
    url = f"zenoh://127.0.0.1:{rport}"
    live = _Procs()
    with (tempfile.TemporaryDirectory(prefix="auv-hil-soak-") as tmp,
          bar(duration, f"soak {pairs} pairs", "s", progress) as done):
        try:
            return _soak(_Fleet(Path(tmp), live, endpoint, url), pairs, duration,
                         router_restart_at, controller, scenario, done)
        finally:
            live.end_all()


class _Fleet:
    """The soak's router and pairs: where their files go, how they are started and stopped."""

    def __init__(self, d: Path, live: _Procs, endpoint: str, url: str) -> None:
        self.d, self.live, self.endpoint, self.url = d, live, endpoint, url
        self.router = live.spawn("zenoh-router", "--listen", endpoint)
        self.plants: list[subprocess.Popen] = []
        self.bridges: list[subprocess.Popen] = []

    def start_pairs(self, pairs: int, duration: float, controller: str, scenario: str) -> None:
        """Pair i: vehicle sysid i + 1 and its controller, real time, clients of the router;
        returns once every vehicle's clock runs (ServiceError if one never starts)."""
        d, url, endpoint = self.d, self.url, self.endpoint
        for i in range(pairs):
            sysid = str(i + 1)
            self.plants.append(self.live.spawn(
                "plant", "--scenario", scenario, "--clock", "realtime", "--listen", url,
                "--zenoh-connect", endpoint, "--sysid", sysid, "--duration", str(duration),
                "--stats-json", str(d / f"plant{i}.json"), "--ready-file", str(d / f"ready{i}")))
            self.bridges.append(self.live.spawn(
                "bridge", "--controller", controller, "--connect", url, "--zenoh-connect",
                endpoint, "--target-system", sysid, "--scenario", scenario, "--clock", "realtime",
                "--stats-json", str(d / f"bridge{i}.json")))
        deadline = time.monotonic() + 120.0
        while not all((d / f"ready{i}").exists() for i in range(pairs)):
            if time.monotonic() > deadline or any(p.poll() is not None for p in self.plants):
                raise ServiceError("soak: not every pair started")
            time.sleep(0.1)

    @property
    def services(self) -> list[subprocess.Popen]:
        """plant 0, bridge 0, plant 1, bridge 1, ..."""
        return [q for pair in zip(self.plants, self.bridges, strict=True) for q in pair]

    def restart_router(self) -> None:
        """Kill the router (SIGKILL) and start a new one on the same endpoint 1 s later."""
        self.router.send_signal(signal.SIGKILL)
        self.router.wait()
        time.sleep(1.0)
        self.router = self.live.spawn("zenoh-router", "--listen", self.endpoint)

    def stop(self, duration: float) -> tuple[list[int], int]:
        """Wait for the vehicles, then stop the controllers and the router; the vehicles' exit
        codes and how many controllers had to be killed."""
        codes = [p.wait(timeout=duration + 120) for p in self.plants]
        for b in self.bridges:
            b.send_signal(signal.SIGTERM)
        hung = 0
        for b in self.bridges:   # stats are written before the link closes; a hang still ends
            try:
                b.wait(timeout=30)
            except subprocess.TimeoutExpired:
                b.kill()
                b.wait()
                hung += 1
        self.router.send_signal(signal.SIGTERM)
        self.router.wait(timeout=30)
        return codes, hung


class _Load:
    """Each service's resident memory and CPU time at the first probe and at its last reading
    before it stopped, the router's CPU time, and the machine's least free memory."""

    def __init__(self, procs: list[subprocess.Popen], router: subprocess.Popen) -> None:
        self.procs = procs
        self.mem0 = [rss_kib(q.pid) for q in procs]
        self.mem1 = list(self.mem0)
        self.cpu0 = [cpu_s(q.pid) for q in procs]
        self.cpu1 = list(self.cpu0)
        self.router_cpu = [cpu_s(router.pid), cpu_s(router.pid)]
        self.t_cpu0 = self.t_cpu1 = time.monotonic()
        self.mem_free_min = mem_available_mib()

    def sample(self, router: subprocess.Popen | None) -> None:
        """One probe of every running service (and of the router, unless None: restarted)."""
        for j, q in enumerate(self.procs):
            if q.poll() is None and (r := rss_kib(q.pid)) is not None:
                self.mem1[j] = r
            if q.poll() is None and (c := cpu_s(q.pid)) is not None:
                self.cpu1[j], self.t_cpu1 = c, time.monotonic()
        if router is not None and (c := cpu_s(router.pid)) is not None:
            self.router_cpu[1] = c
        self.mem_free_min = min(self.mem_free_min, mem_available_mib())

    def rss(self, j: int) -> list[int | None]:
        return [self.mem0[j], self.mem1[j]]

    def report(self) -> dict:
        span = max(self.t_cpu1 - self.t_cpu0, 1e-9)
        ncpu = len(os.sched_getaffinity(0))
        services = sum((b or 0.0) - (a or 0.0) for a, b in zip(self.cpu0, self.cpu1, strict=True))
        return {"cpus": ncpu, "services_cpu_share": services / span / ncpu,
                "router_core_share": ((self.router_cpu[1] or 0) - (self.router_cpu[0] or 0))
                / span,
                "services_rss_mib": sum(m or 0 for m in self.mem1) / 1024,
                "mem_available_min_mib": self.mem_free_min}


def _pair_report(d: Path, i: int, code: int, load: _Load) -> dict:
    """Pair i's line of the report, from the stats both services wrote."""
    if not ((d / f"plant{i}.json").exists() and (d / f"bridge{i}.json").exists()):
        return {"sysid": i + 1, "plant_exit": code, "cmds_sent": 0, "cmds_received": 0,
                "cmds_lost": 0, "latency_ms": None, "deadline_misses": 0,
                "failsafe_events": 0, "failsafe_periods": [], "rss_kib": {},
                "error": "no stats written"}
    ps = json.loads((d / f"plant{i}.json").read_text())
    bs = json.loads((d / f"bridge{i}.json").read_text())
    sent = bs["cmds_sent"]
    return {"sysid": i + 1, "plant_exit": code, "cmds_sent": sent,
            "cmds_received": ps["cmds_received"],
            "cmds_lost": max(0, sent - ps["cmds_received"]),
            "latency_ms": ps["rx_latency_ms"], "deadline_misses": bs["deadline_misses"],
            "failsafe_events": ps["failsafe_events"],
            "failsafe_periods": ps["failsafe_periods"],
            "rss_kib": {"plant": load.rss(2 * i), "bridge": load.rss(2 * i + 1)}}


def _soak(fleet: _Fleet, pairs: int, duration: float, router_restart_at: float | None,
          controller: str, scenario: str, done: tqdm) -> dict:
    time.sleep(1.0)   # the router is up
    fleet.start_pairs(pairs, duration, controller, scenario)
    t0 = time.monotonic()                              # every vehicle's clock runs
    time.sleep(min(3.0, duration / 4))
    load = _Load(fleet.services, fleet.router)
    restarted = False
    while any(p.poll() is None for p in fleet.plants):
        elapsed = time.monotonic() - t0
        if elapsed > duration + 120:
            raise ServiceError("soak: the vehicles did not finish")
        if router_restart_at is not None and not restarted and elapsed >= router_restart_at:
            fleet.restart_router()
            restarted = True
        load.sample(None if restarted else fleet.router)
        done.update(min(elapsed, duration) - done.n)
        time.sleep(0.2)
    codes, hung = fleet.stop(duration)
    return {"pairs": pairs, "duration_s": duration, "router_restart_at": router_restart_at,
            "controller": controller, "bridges_hung_on_exit": hung,
            "per_pair": [_pair_report(fleet.d, i, codes[i], load) for i in range(pairs)],
            "load": load.report()}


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
                   limit: int = 64, progress: bool = False) -> dict:
    """Soak runs of ``start``, ``start + step``, ... pairs until one is not :func:`healthy`;
    the largest healthy count, what limited the first failing run, and every run's load.
    ``progress``: each run's bar on stderr."""
    runs, best = [], 0
    for n in range(start, limit + 1, step):
        try:
            r = run_soak(n, duration, progress=progress)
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
