"""``auv-hil bench``: where the time goes, measured on this machine (BLAS pinned to 1 thread).

Controllers' step time over a full ``max-current`` run (in-process, compiled kernels loaded
first) with MPC1's breakdown; each QP backend alone on MPC1's recorded QPs with its accuracy
against DAQP's exact solution; the plant's physics step; the lockstep SITL real-time factor over
UDP and Zenoh beside the in-process run; and real-time loopback latency (state stamped -> command
received at the vehicle, no impairment).
"""

from __future__ import annotations

import time

import numpy as np

from auv_hil.controllers import make_controller
from auv_hil.controllers.mpc1 import MPC1
from auv_hil.controllers.qp import make_qp
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.offline.closed_loop import run_closed_loop
from plant_sim.plant import Plant


def _stats(a) -> dict:
    a = np.asarray(a, float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def controllers(sc, model) -> dict:
    out = {}
    for name in ("mpc1", "mpc2", "mpc3"):
        ctrl = make_controller(name, model, sc.Ts)
        ctrl.step(0.0, sc.eta0, sc.nu0, sc.eta_ref(0.0))  # load compiled kernels
        Plant(model, sc.current, sc.dt, sc.eta0, sc.nu0).step(np.zeros(6))
        if isinstance(ctrl, MPC1):
            ctrl.profile = {k: [] for k in ("model_us", "terminal_us", "prediction_us",
                                            "qp_us")}
        log = run_closed_loop(sc, model, ctrl)
        out[name] = {"step_us": _stats(log.step_us), "wall_s": log.wall_s}
        if isinstance(ctrl, MPC1):
            out[name]["breakdown_us"] = {k: _stats(v[1:]) for k, v in ctrl.profile.items()}
            out[name]["dare_fallbacks"] = ctrl.dare_fallbacks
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
    seq = record_qps(sc, model)
    out, exact = {}, None
    for name in ("daqp", "osqp"):
        qp = make_qp(name, 12, seq[0][2].shape[0])
        times, zs = [], []
        for H, f, A, lo, hi in seq:
            t0 = time.perf_counter()
            zs.append(qp.solve(H, f, A, lo, hi).z)
            times.append((time.perf_counter() - t0) * 1e6)
        exact = zs if exact is None else exact
        err = max(np.linalg.norm(z - e) / max(np.linalg.norm(e), 1e-12)
                  for z, e in zip(zs, exact, strict=True))
        out[name] = {"solve_us": _stats(times), "max_rel_err_vs_daqp": float(err)}
    return out


def plant_step(sc, model) -> dict:
    p = Plant(model, Current("paper", 0.2, 0.47, 0.2), sc.dt, sc.eta0, sc.nu0)
    p.step(np.zeros(6), 1)
    times = []
    for _ in range(300):
        t0 = time.perf_counter()
        p.step(np.array([10.0, 5, 59, 0, 1, 2]), 10)
        times.append((time.perf_counter() - t0) / 10 * 1e6)
    ref = Plant(model, Current(), sc.dt, sc.eta0, sc.nu0, compiled=False)
    t0 = time.perf_counter()
    ref.step(np.zeros(6), 200)
    return {"compiled_us": _stats(times),
            "reference_numpy_us": (time.perf_counter() - t0) / 200 * 1e6}


def sitl(inproc_wall: float) -> dict:
    from auv_hil.harness.sitl import SitlOptions, run_sitl
    out = {}
    for tr in ("udp", "zenoh"):
        r = run_sitl(SitlOptions(transport=tr, clock="lockstep", controller="mpc1"))
        out[tr] = {"real_time_factor": r["real_time_factor"], "wall_s": r["wall_s"],
                   "ratio_to_inprocess": r["wall_s"] / inproc_wall}
    r = run_sitl(SitlOptions(transport="udp", clock="realtime", controller="mpc1-robust"))
    out["realtime_latency_ms"] = r["services"]["plant"]["rx_latency_ms"]
    out["realtime_applied_latency_ms"] = r["latency_ms"]
    return out


def run_bench(with_sitl: bool = True) -> dict:
    sc = load_scenario("max-current")
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    res = controllers(sc, model)
    res["qp"] = qp_backends(sc, model)
    res["plant"] = plant_step(sc, model)
    if with_sitl:
        res["sitl"] = sitl(res["mpc1"]["wall_s"])
    return res


def print_report(r: dict) -> None:
    print("| controller | step median us | step p99 us | in-process wall s |")
    print("|---|---|---|---|")
    for n in ("mpc1", "mpc2", "mpc3"):
        c = r[n]
        print(f"| {n} | {c['step_us']['median']:.0f} | {c['step_us']['p99']:.0f} | "
              f"{c['wall_s']:.3f} |")
    print("\n| MPC1 part | median us | p99 us |\n|---|---|---|")
    for k, v in r["mpc1"]["breakdown_us"].items():
        print(f"| {k[:-3]} | {v['median']:.1f} | {v['p99']:.1f} |")
    print("\n| QP backend | solve median us | p99 us | max rel. error vs DAQP |\n|---|---|---|---|")
    for k, v in r["qp"].items():
        print(f"| {k} | {v['solve_us']['median']:.0f} | {v['solve_us']['p99']:.0f} | "
              f"{v['max_rel_err_vs_daqp']:.1e} |")
    pl = r["plant"]
    print(f"\nplant physics step: {pl['compiled_us']['median']:.1f} us compiled "
          f"(numpy reference {pl['reference_numpy_us']:.0f} us)")
    if "sitl" in r:
        s = r["sitl"]
        for tr in ("udp", "zenoh"):
            print(f"lockstep SITL over {tr}: {s[tr]['real_time_factor']:.0f}x real time, "
                  f"{s[tr]['wall_s']:.3f} s = {s[tr]['ratio_to_inprocess']:.2f}x the "
                  "in-process run")
        lat = s["realtime_latency_ms"]
        print(f"real-time loopback latency (state stamped -> command received): "
              f"median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms")
