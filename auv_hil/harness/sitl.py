"""``auv-hil sitl``: plant and bridge as two processes on loopback, one scenario end to end."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, lockstep_cpu, service_cmd, service_env
from auv_hil.link.transport.impair import Impairment
from auv_hil.model.scenario import load_scenario
from auv_hil.offline.closed_loop import RunLog, metrics


@dataclass
class SitlOptions:
    transport: str = "udp"
    clock: str = "lockstep"
    controller: str = "mpc1"
    scenario: str = "max-current"
    compute_delay_ms: float = 0.0
    tlog: str | None = None
    plot: str | None = None
    impairment: Impairment = field(default_factory=Impairment)
    extra_plant_args: list[str] = field(default_factory=list)
    signing_key: str | None = None
    autopilot: str = "auv-hil"
    pin: bool = True   # lockstep: both services on one CPU (see lockstep_cpu)
    busy_poll_us: float = 0.0  # both services poll without sleeping; each then owns a CPU
    ardusub_sitl: str | None = None   # ArduSub SITL firmware: fly it (auv_hil.harness.ardusub_sitl)
    speedup: float | None = None      # with ardusub_sitl: the firmware's --speedup
    ardusub_params: dict = field(default_factory=dict)   # with ardusub_sitl: firmware defaults
    progress: bool = False   # with ardusub_sitl: a bar of the scenario's seconds on stderr
    navigation: str | None = None   # with ardusub_sitl: "gps" or "dvl" (None: the scenario's)


def _impair_args(im: Impairment, seed_offset: int) -> list[str]:
    if not im.active:
        return []
    return ["--latency-ms", str(im.latency_ms), "--jitter-ms", str(im.jitter_ms),
            "--loss", str(im.loss), "--reorder", str(im.reorder),
            "--impair-seed", str(im.seed + seed_offset)]


def _commands(opt: SitlOptions, url: str, d: Path) -> tuple[list[str], list[str]]:
    """The plant's and the bridge's command lines for one session writing into ``d``."""
    pin_p = pin_b = []
    if opt.busy_poll_us > 0 and opt.pin:   # a spinning service must not share its CPU
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:
            pin_p, pin_b = ["--cpu", str(cpus[-2])], ["--cpu", str(cpus[-1])]
    elif opt.pin and opt.clock == "lockstep":
        pin_p = pin_b = ["--cpu", str(lockstep_cpu())]
    busy = ["--busy-poll-us", str(opt.busy_poll_us)] if opt.busy_poll_us > 0 else []
    key = ["--signing-key", opt.signing_key] if opt.signing_key else []
    ardusub = opt.autopilot == "ardusub"
    plant = service_cmd("plant", "--scenario", opt.scenario, "--clock", opt.clock, "--listen",
                        url, "--stats-json", str(d / "plant.json"), "--record",
                        str(d / "rec.npz"), "--compute-delay-ms", str(opt.compute_delay_ms),
                        *(["--tlog", opt.tlog] if opt.tlog else []),
                        *_impair_args(opt.impairment, 0), *opt.extra_plant_args, *key,
                        *(["--profile", "ardusub"] if ardusub else []), *pin_p, *busy)
    bridge = service_cmd("bridge", "--controller", opt.controller, "--connect", url,
                         "--scenario", opt.scenario, "--clock", opt.clock, "--stats-json",
                         str(d / "bridge.json"), *_impair_args(opt.impairment, 1000), *key,
                         *(["--autopilot", "ardusub"] if ardusub else []), *pin_b, *busy)
    return plant, bridge


def _supervise(plant: subprocess.Popen, bridge: subprocess.Popen, limit: float) -> tuple[str, str]:
    """Wait for the plant to finish its scenario, then stop the bridge; (plant's, bridge's)
    stderr. A bridge that dies early or a plant past ``limit`` s ends the session at once, with
    both processes ended."""
    t0 = time.monotonic()
    try:
        while plant.poll() is None:
            if bridge.poll() is not None:
                plant.kill()
                raise ServiceError("sitl: the bridge exited early "
                                   f"({bridge.returncode}): {bridge.stderr.read().strip()}")
            if time.monotonic() - t0 > limit:
                plant.kill()
                bridge.kill()
                raise ServiceError(f"sitl: the plant did not finish within {limit:.0f} s")
            time.sleep(0.05)
        _, plant_err = plant.communicate()
    finally:
        if bridge.poll() is None:
            bridge.send_signal(signal.SIGTERM)
        try:
            _, bridge_err = bridge.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            bridge.kill()
            _, bridge_err = bridge.communicate()
    if plant.returncode != 0:
        raise ServiceError(f"sitl: plant exited with {plant.returncode}: {plant_err.strip()}")
    return plant_err, bridge_err


def run_sitl(opt: SitlOptions) -> dict:
    """Run one SITL session; returns the report dict (keys: docs/reproduction.md, SITL). With
    ``autopilot = "ardusub"`` and ``ardusub_sitl`` set, ArduSub's own firmware is in the loop
    (``auv_hil.harness.ardusub_sitl``)."""
    if opt.autopilot == "ardusub" and opt.ardusub_sitl:
        from auv_hil.harness import ardusub_sitl as fw
        from auv_hil.service.progress import bar
        total = load_scenario(opt.scenario).duration_s
        with bar(total, "ardusub sitl", "s", opt.progress) as done:
            return fw.run_ardusub_sitl(fw.ArduSubSitlOptions(
                opt.ardusub_sitl, opt.controller, opt.scenario,
                speedup=opt.speedup or fw.DEFAULT_SPEEDUP, tlog=opt.tlog, plot=opt.plot,
                extra_params=dict(opt.ardusub_params), navigation=opt.navigation,
                on_tick=lambda t: done.update(min(max(t, 0.0), total) - done.n)))
    scenario = load_scenario(opt.scenario)
    port = free_port(socket.SOCK_DGRAM if opt.transport == "udp" else socket.SOCK_STREAM)
    url = f"{opt.transport}://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="auv-hil-sitl-") as tmp:
        d = Path(tmp)
        plant_cmd, bridge_cmd = _commands(opt, url, d)
        env = service_env()
        t0 = time.monotonic()
        plant = subprocess.Popen(plant_cmd, env=env, stderr=subprocess.PIPE, text=True)
        bridge = subprocess.Popen(bridge_cmd, env=env, stderr=subprocess.PIPE, text=True)
        limit = 600.0 if opt.clock == "lockstep" else scenario.duration_s + 60.0
        _, bridge_err = _supervise(plant, bridge, limit)
        wall = time.monotonic() - t0
        if not (d / "bridge.json").exists():
            raise ServiceError(f"sitl: bridge wrote no stats: {bridge_err.strip()}")
        ps = json.loads((d / "plant.json").read_text())
        bs = json.loads((d / "bridge.json").read_text())
        rec = np.load(d / "rec.npz")
        frames = int(rec["frames"])
        failure = ps.get("plant_failure")
        cut = frames + 1 if failure else len(rec["t"])   # a failed plant: its log ends there
        log = RunLog(rec["t"][:cut], rec["x"][:cut], rec["ref"][:cut], rec["tau"][:cut - 1],
                     np.zeros(0), failure=failure, broach_z=ps["broach_z"],
                     surface_s=ps["surface_s"])
    if frames < scenario.n_control and not failure:
        raise ServiceError(f"sitl: only {frames} of {scenario.n_control} frames ran")
    sent = bs["cmds_sent"] + bs["cmd_resends"]
    lost = max(0, sent - ps["cmds_received"])
    out = {"transport": opt.transport, "clock": opt.clock, "controller": opt.controller,
           "autopilot": opt.autopilot,
           "scenario": scenario.name, **metrics(log), "duration_s": scenario.duration_s,
           "wall_s": ps["loop_wall_s"], "session_wall_s": wall,
           "real_time_factor": ps["real_time_factor"], "state_msgs": ps["state_msgs_sent"],
           "cmd_msgs": sent, "cmds_lost": lost,
           "cmds_lost_fraction": lost / sent if sent else 0.0,
           "deadline_misses": bs["deadline_misses"], "latency_ms": ps["latency_ms"],
           "services": {"plant": ps, "bridge": bs}}
    if opt.plot:
        from auv_hil.offline.compare import plot
        plot({opt.controller: log}, f"sitl {opt.transport}/{opt.clock}: {scenario.name}", opt.plot)
    return out


def print_table(results: list[dict]) -> None:
    """Markdown table of SITL results."""
    print("| controller | transport/clock | x / y / z RMSE mm | final pos. error mm | diverged "
          "| RTF | states | cmds | lost | deadline misses | latency ms p50/p99 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        rm, fe, lat = r["rmse"], r["final_error"], r["latency_ms"]
        fpos = max(fe["x_mm"], fe["y_mm"], fe["z_mm"])
        lat_s = "-" if lat["median"] is None else f"{lat['median']:.1f} / {lat['p99']:.1f}"
        ap = "" if r.get("autopilot", "auv-hil") == "auv-hil" else f" ({r['autopilot']})"
        div = (f"{r['divergence_reason']} at {r['diverged_at_s']:.1f} s" if r.get("diverged")
               else "no")
        print(f"| {r['controller']} | {r['transport']}/{r['clock']}{ap} | {rm['x_mm']:.2f} / "
              f"{rm['y_mm']:.2f} / {rm['z_mm']:.2f} | {fpos:.2f} | {div} | "
              f"{r['real_time_factor']:.1f} "
              f"| {r['state_msgs']} | {r['cmd_msgs']} | {r['cmds_lost']} | "
              f"{r['deadline_misses']} | {lat_s} |")
