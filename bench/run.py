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
