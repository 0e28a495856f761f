"""The PID benchmark's bandwidth: a sweep over the docking envelope (``pid-dp``'s default is the
best of it; docs/tracking.md has the table).

    python tools/sweep_pid.py [N] [w1,w2,...]

For each bandwidth w (rad/s), ``pid-dp`` with that w runs the N-point Sobol' envelope sample
(seed 0, the envelope campaign's) at both INS levels; printed: the share docked, the median
and worst final position error (mm) and attitude error (mrad), and the worst roll (rad).
"""

from __future__ import annotations

import sys

import numpy as np

import auv_hil  # noqa: F401  (pins BLAS threads)
from auv_hil.controllers import make_controller
from auv_hil.model.dynamics import Model
from auv_hil.model.vehicle import load_vehicle
from auv_hil.offline import envelope as env
from auv_hil.offline.campaign import Case, case_scenario
from auv_hil.offline.closed_loop import metrics, run_closed_loop


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 32
    ws = [float(w) for w in (sys.argv[2] if len(sys.argv) > 2 else "2,3,4,5,6").split(",")]
    points = env.sample(n, 0)
    print("| w rad/s | docked | final pos. mm median / max | final att. mrad median / max "
          "| peak roll rad |")
    print("|---|---|---|---|---|")
    for w in ws:
        runs = []
        for sc_name in ("max-current", "max-current-realistic-ins"):
            for p in points:
                case = Case(sc_name, "pid-dp", tuple(sorted(p.items())), 0, 60.0)
                sc = case_scenario(case)
                model = Model.from_vehicle(load_vehicle(sc.vehicle))
                log = run_closed_loop(sc, model, make_controller("pid-dp", model, sc.Ts,
                                                                 bandwidth=w))
                r = metrics(log)
                runs.append(r)
        pos = np.array([env.final_pos_mm(r) for r in runs])
        att = np.array([env.final_att_mrad(r) for r in runs])
        docked = sum(env.outcome(r) == "docked" for r in runs)
        roll = max(r["peak_attitude"]["roll_rad"] for r in runs)
        print(f"| {w:g} | {docked} of {len(runs)} | {np.median(pos):.2f} / {pos.max():.2f} | "
              f"{np.median(att):.2f} / {att.max():.2f} | {roll:.3f} |", flush=True)


if __name__ == "__main__":
    main()
