"""``auv-hil bench``: where the time goes, measured on this machine (BLAS pinned to 1 thread).

Controllers' step time over a full ``max-current`` run (in-process, every compiled path warmed
first: :func:`auv_hil.controllers.warmup.warm_up`) with MPC1's breakdown; each QP backend alone
on MPC1's recorded QPs with its accuracy against DAQP's exact solution, and the DAQP wrapper's own
cost over the raw solver call; the plant's physics step; then, for each poll mode (sleeping, the
default, and ``--busy-poll-us`` with each service on a CPU of its own), the lockstep SITL wall
time over UDP and Zenoh beside the in-process run and the real-time loopback latency (state
stamped -> command received at the vehicle, no impairment); a service's import time and memory;
and the loop under a flood (``auv_hil.harness.flood``), unsigned and signed.
"""

from __future__ import annotations

import time

import numpy as np

from auv_hil.controllers import make_controller
from auv_hil.controllers.mpc1 import MPC1
from auv_hil.controllers.qp import make_qp
from auv_hil.controllers.warmup import warm_up
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.offline.closed_loop import run_closed_loop
from auv_hil.service.progress import bar
from auv_hil.sim.plant import Plant


def _stats(a) -> dict:
    a = np.asarray(a, float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def controllers(sc, model) -> dict:
    out = {}
    Plant(model, sc.current, sc.dt, sc.eta0, sc.nu0).step(np.zeros(6))   # the plant kernel
    for name in ("mpc1", "mpc1-robust", "mpc2", "mpc3"):
        ctrl = make_controller(name, model, sc.Ts)
        warm_up(ctrl, sc.eta0, sc.nu0, sc.eta_ref(sc.duration_s))
        mpc = getattr(ctrl, "inner", ctrl)   # behind an approach planner, the MPC itself
        if isinstance(mpc, MPC1):
            mpc.profile = {k: [] for k in ("model_us", "terminal_us", "prediction_us",
                                           "qp_us")}
        log = run_closed_loop(sc, model, ctrl)
        out[name] = {"step_us": _stats(log.step_us), "wall_s": log.wall_s}
        if isinstance(mpc, MPC1):
            out[name]["breakdown_us"] = {k: _stats(v[1:]) for k, v in mpc.profile.items()}
            out[name]["dare_fallbacks"] = mpc.dare_fallbacks
    return out


def record_qps(sc, model) -> list[tuple[np.ndarray, ...]]:
    """(H, f, A, lo, hi) of every QP MPC1 solves in a run of scenario ``sc``."""
    ctrl = MPC1(model, sc.Ts)
    seq = []
    orig = ctrl._solve

    def spy(qp, H, f, A, lo, hi):
        seq.append((H.copy(), f.copy(), A.copy(), lo.copy(), hi.copy()))
        return orig(qp, H, f, A, lo, hi)

    ctrl._solve = spy
    run_closed_loop(sc, model, ctrl)
    return seq


def qp_backends(sc, model) -> dict:
    """Each backend over MPC1's recorded QPs (best of 3 passes), and DAQP's raw call beside its
    wrapper: the difference is the wrapper's own cost."""
    import daqp
    seq = record_qps(sc, model)
    out, exact = {}, None
    sense = np.zeros(seq[0][2].shape[0], dtype=np.int32)
    raw = []
    for _ in range(3):
        times = []
        for H, f, A, lo, hi in seq:
            t0 = time.perf_counter()
            daqp.solve(H, f, A, hi, lo, sense.copy())
            times.append((time.perf_counter() - t0) * 1e6)
        raw.append(float(np.median(times)))
    out["daqp_raw_us"] = min(raw)
    for name in ("daqp", "osqp"):
        passes = []
        for _ in range(3):
            qp = make_qp(name, 12, seq[0][2].shape[0])
            times, zs = [], []
            for H, f, A, lo, hi in seq:
                t0 = time.perf_counter()
                zs.append(qp.solve(H, f, A, lo, hi).z)
                times.append((time.perf_counter() - t0) * 1e6)
            passes.append(times)
        times = min(passes, key=np.median)
        exact = zs if exact is None else exact
        err = max(np.linalg.norm(z - e) / max(np.linalg.norm(e), 1e-12)
                  for z, e in zip(zs, exact, strict=True))
        out[name] = {"solve_us": _stats(times), "max_rel_err_vs_daqp": float(err)}
    out["daqp_wrapper_us"] = out["daqp"]["solve_us"]["median"] - out["daqp_raw_us"]
    return out


def plant_step(sc, model) -> dict:
    p = Plant(model, Current("paper", 0.2, 0.47, 0.2), sc.dt, sc.eta0, sc.nu0)
    p.step(np.zeros(6), 1)
    times = []
    for _ in range(300):
        t0 = time.perf_counter()
        p.step(np.array([10.0, 5, 59, 0, 1, 2]), 10)
        times.append((time.perf_counter() - t0) / 10 * 1e6)
    ref = Plant(model, Current(), sc.dt, sc.eta0, sc.nu0, kernels="numpy")
    t0 = time.perf_counter()
    ref.step(np.zeros(6), 200)
    return {"compiled_us": _stats(times),
            "reference_numpy_us": (time.perf_counter() - t0) / 200 * 1e6}


BUSY_POLL_US = 20_000.0   # the bench's busy-poll: spin through a whole wait (the flag's maximum)


def sitl(inproc_wall: float, busy_poll_us: float) -> dict:
    """Lockstep SITL over UDP and Zenoh against the in-process wall time, and the real-time
    loopback latency, in one poll mode."""
    from auv_hil.harness.sitl import SitlOptions, run_sitl
    out = {"busy_poll_us": busy_poll_us}
    for tr in ("udp", "zenoh"):
        r = run_sitl(SitlOptions(transport=tr, clock="lockstep", controller="mpc1",
                                 busy_poll_us=busy_poll_us))
        out[tr] = {"real_time_factor": r["real_time_factor"], "wall_s": r["wall_s"],
                   "ratio_to_inprocess": r["wall_s"] / inproc_wall}
    r = run_sitl(SitlOptions(transport="udp", clock="realtime", controller="mpc1-robust",
                             busy_poll_us=busy_poll_us))
    out["realtime_latency_ms"] = r["services"]["plant"]["rx_latency_ms"]
    out["realtime_applied_latency_ms"] = r["latency_ms"]
    return out


_WEIGHT = r"""
import json, sys, time
t0 = time.perf_counter()
if sys.argv[1] == "bridge":
    from bridge.service import BridgeConfig as Config, BridgeService as Service
else:
    from plant_sim.service import PlantConfig as Config, PlantService as Service
t1 = time.perf_counter()
from auv_hil.harness.procs import free_port
url = f"udp://127.0.0.1:{free_port()}"
if sys.argv[1] == "bridge":
    cfg = Config(controller=sys.argv[2], connect=url, scenario="max-current", clock="realtime")
else:
    cfg = Config(scenario="max-current", listen=url, clock="realtime")
s = Service(cfg)
t2 = time.perf_counter()
status = dict(l.split(":", 1) for l in open("/proc/self/status"))
kib = lambda k: int(status[k].split()[0])
mods = sorted({m.split(".")[0] for m in sys.modules} & {"filterpy", "matplotlib", "dask", "zenoh",
                                                        "osqp", "numba"})
print(json.dumps({"import_s": t1 - t0, "ready_s": t2 - t0, "rss_mb": kib("VmRSS") / 1024,
                  "peak_rss_mb": kib("VmHWM") / 1024, "modules": mods}))
"""


def service_weight(service: str, controller: str = "mpc1-robust") -> dict:
    """One service (``bridge`` for ``controller``, or ``plant``) over UDP in a fresh
    interpreter: the import of the service, the time to a warmed service ready to serve (its
    kernels loaded), its RSS then, and which heavy packages it loaded (median of 3 starts)."""
    import json
    import subprocess
    import sys

    from auv_hil.harness.procs import service_env
    runs = [json.loads(subprocess.run([sys.executable, "-c", _WEIGHT, service, controller],
                                      env=service_env(), capture_output=True, text=True,
                                      check=True).stdout) for _ in range(3)]
    out = {k: float(np.median([r[k] for r in runs])) for k in ("import_s", "ready_s", "rss_mb",
                                                                "peak_rss_mb")}
    return {"service": service, "controller": controller if service == "bridge" else None,
            **out, "modules": runs[0]["modules"]}


def flood(rate: float = 20000.0) -> dict:
    """The real-time ``mpc1-robust`` ``max-current`` run flooded at ``rate``/s, unsigned and
    signed."""
    import os
    import tempfile

    from auv_hil.harness.flood import FloodOptions, run_flood
    out = {}
    with tempfile.TemporaryDirectory() as d:
        key = os.path.join(d, "k.key")
        with open(os.open(key, os.O_WRONLY | os.O_CREAT, 0o600), "w") as fh:
            fh.write(os.urandom(32).hex())
        for name, k in (("unsigned", None), ("signed", key)):
            r = run_flood(FloodOptions(rate, signing_key=k))
            fe = r["final_error"]
            out[name] = {"rate_each": r["relay"]["flood_rate_each"],
                         "final_pos_error_mm": max(fe["x_mm"], fe["y_mm"], fe["z_mm"]),
                         "real_time_factor": r["real_time_factor"],
                         "failsafe_events": r["failsafe_events"],
                         "state_timeouts": r["state_timeouts"],
                         "plant_refused_peak_per_s":
                             r["services"]["plant"]["refused_per_s_peak"]}
    return out


def run_bench(with_sitl: bool = True, with_flood: bool = True, progress: bool = False) -> dict:
    """Every measurement of the module docstring; ``progress``: a bar of the parts done, with
    its ETA, on stderr (the parts differ in length: the ETA is a rough one)."""
    parts = 4 + 2 * with_sitl + with_flood
    with bar(parts, "bench", "part", progress) as done:
        def part(name: str, fn, *args):
            done.set_postfix_str(name)
            out = fn(*args)
            done.update(1)
            return out
        sc = load_scenario("max-current")
        model = Model.from_vehicle(load_vehicle(sc.vehicle))
        res = part("controllers", controllers, sc, model)
        res["qp"] = part("qp", qp_backends, sc, model)
        res["plant"] = part("plant", plant_step, sc, model)
        res["service"] = part("services", lambda: {s: service_weight(s)
                                                   for s in ("bridge", "plant")})
        if with_sitl:
            res["sitl"] = {mode: part(f"sitl {mode}", sitl, res["mpc1"]["wall_s"], us)
                           for mode, us in (("sleep", 0.0), ("busy_poll", BUSY_POLL_US))}
        if with_flood:
            res["flood"] = part("flood", flood)
    return res


def print_report(r: dict) -> None:
    print("| controller | step median us | step p99 us | in-process wall s |")
    print("|---|---|---|---|")
    for n in ("mpc1", "mpc1-robust", "mpc2", "mpc3"):
        c = r[n]
        print(f"| {n} | {c['step_us']['median']:.0f} | {c['step_us']['p99']:.0f} | "
              f"{c['wall_s']:.3f} |")
    print("\n| MPC1 part | median us | p99 us |\n|---|---|---|")
    for k, v in r["mpc1"]["breakdown_us"].items():
        print(f"| {k[:-3]} | {v['median']:.1f} | {v['p99']:.1f} |")
    print("\n| QP backend | solve median us | p99 us | max rel. error vs DAQP |\n|---|---|---|---|")
    for k, v in r["qp"].items():
        if not isinstance(v, dict):   # the wrapper's own cost, printed below
            continue
        print(f"| {k} | {v['solve_us']['median']:.0f} | {v['solve_us']['p99']:.0f} | "
              f"{v['max_rel_err_vs_daqp']:.1e} |")
    pl = r["plant"]
    print(f"\nplant physics step: {pl['compiled_us']['median']:.1f} us compiled "
          f"(numpy reference {pl['reference_numpy_us']:.0f} us)")
    print(f"DAQP wrapper's own cost: {r['qp']['daqp_wrapper_us']:.1f} us over the raw call "
          f"({r['qp']['daqp_raw_us']:.1f} us)")
    for sv in r["service"].values():
        what = sv["service"] + (f" ({sv['controller']})" if sv["controller"] else "")
        print(f"{what}, UDP: import {sv['import_s']:.2f} s, ready (kernels loaded) "
              f"{sv['ready_s']:.2f} s, RSS {sv['rss_mb']:.0f} MB, heavy packages loaded: "
              f"{', '.join(sv['modules']) or 'none'}")
    for mode, s in r.get("sitl", {}).items():
        for tr in ("udp", "zenoh"):
            print(f"[{mode}] lockstep SITL over {tr}: {s[tr]['real_time_factor']:.0f}x real "
                  f"time, {s[tr]['wall_s']:.3f} s = {s[tr]['ratio_to_inprocess']:.2f}x the "
                  "in-process run")
        lat = s["realtime_latency_ms"]
        print(f"[{mode}] real-time loopback latency (state stamped -> command received): "
              f"median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms")
    for name, f in r.get("flood", {}).items():
        print(f"flood {f['rate_each']:.0f}/s to each service, {name}: final error "
              f"{f['final_pos_error_mm']:.2f} mm, RTF {f['real_time_factor']:.3f}, failsafes "
              f"{f['failsafe_events']}, state timeouts {f['state_timeouts']}")
