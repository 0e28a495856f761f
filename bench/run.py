"""Benchmarks (``make bench``): controller step time per QP backend and plant physics step time.

BLAS is pinned to one thread before numpy loads (default threading multiplies p99 by 20).
Prints a table and writes ``bench/results.json`` (or the path given as the first argument).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from auv_hil.compare import run_one  # noqa: E402
from auv_hil.current import Current  # noqa: E402
from auv_hil.dynamics import Model  # noqa: E402
from auv_hil.plant import Plant  # noqa: E402
from auv_hil.scenario import load_scenario  # noqa: E402
from auv_hil.vehicle import load_vehicle  # noqa: E402


def qp_bench(sc, model) -> dict:
    """Time each backend alone on the QP sequence recorded from an MPC1 max-current run."""
    from auv_hil.closed_loop import run_closed_loop
    from auv_hil.controllers.mpc1 import MPC1
    from auv_hil.controllers.qp import make_qp

    ctrl = MPC1(model, sc.Ts)
    seq = []
    orig = ctrl._solve

    def spy(qp, H, f, A, lo, hi):
        seq.append((H.copy(), f.copy(), A.copy(), lo.copy(), hi.copy()))
        return orig(qp, H, f, A, lo, hi)

    ctrl._solve = spy
    run_closed_loop(sc, model, ctrl)
    out, exact = {}, None
    for name in ("daqp", "osqp"):
        qp = make_qp(name, 12, seq[0][2].shape[0])
        times, zs = [], []
        for H, f, A, lo, hi in seq:
            t0 = time.perf_counter()
            r = qp.solve(H, f, A, lo, hi)
            times.append((time.perf_counter() - t0) * 1e6)
            zs.append(r.z)
        if exact is None:
            exact = zs
        err = max(np.linalg.norm(z - e) / max(np.linalg.norm(e), 1e-12)
                  for z, e in zip(zs, exact, strict=True))
        out[name] = {"median_us": float(np.median(times)),
                     "p99_us": float(np.percentile(times, 99)), "max_rel_err": float(err)}
    return out


def main() -> int:
    out = sys.argv[1] if len(sys.argv) > 1 else "bench/results.json"
    sc = load_scenario("max-current")
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    res: dict = {"scenario": sc.name, "controllers": {}}
    print("| controller | QP | step median us | step p99 us | run wall s |")
    print("|---|---|---|---|---|")
    for name in ("mpc1", "mpc2", "mpc3"):
        for qp in ("daqp", "osqp"):
            entry, _ = run_one(sc, model, name, qp)
            res["controllers"][f"{name}/{qp}"] = {"step_us": entry["step_us"],
                                                  "wall_s": entry["wall_s"]}
            print(f"| {name} | {qp} | {entry['step_us']['median']:.0f} | "
                  f"{entry['step_us']['p99']:.0f} | {entry['wall_s']:.2f} |")
    res["qp"] = qp_bench(sc, model)
    print("\n| QP backend | solve median us | p99 us | max rel. error vs DAQP |")
    print("|---|---|---|---|")
    for name, q in res["qp"].items():
        print(f"| {name} | {q['median_us']:.0f} | {q['p99_us']:.0f} | {q['max_rel_err']:.1e} |")
    p = Plant(model, Current("paper", 0.2, 0.47, 0.2), 0.01, np.zeros(6), np.zeros(6))
    n = 3000
    t0 = time.perf_counter()
    p.step(np.array([10.0, 5, 59, 0, 1, 2]), n)
    us = (time.perf_counter() - t0) / n * 1e6
    res["plant_step_us"] = us
    print(f"\nplant RK4 physics step: {us:.1f} us")
    with open(out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
