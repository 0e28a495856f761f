"""The INS's noise floor while following a dock: how far a feedback loop on the INS's samples
can follow, and how far pid-dp and mpc1-robust do (docs/tracking.md has the tables).

    python tools/noise_floor.py [N]

1. **The floor of a static feedback loop**, analytically. Each axis is a unit mass (pid-dp's
   pole placement through the mass matrix makes it one) sampled at Ts with the wrench held:

       p_{k+1} = p_k + Ts v_k + Ts^2 / 2 u_k,   v_{k+1} = v_k + Ts u_k,
       u_k = -kp (p_k + n_p) - kd (v_k + n_v),

   n_p (m) and n_v (m/s) white with the INS's sigmas (the scenario's ``[ins]``). The stationary
   covariance X of (p, v) solves the discrete Lyapunov equation X = A X A^T + B K S K^T B^T,
   A = A_0 - B K, S = diag(sigma_p^2, sigma_v^2); the RMS 3-D position error is sqrt(3 X_pp).
   Printed for pid-dp's gains (kp = w^2, kd = 2 zeta w) and for the gains that minimise it.
   The model leaves out the hull's damping, the current and the target's motion: it is the
   noise's share alone.
2. **Measured**: the lines and circles of the tracking campaign's first N docks (seed 0), the
   dock's velocity given, at both INS levels, for pid-dp over a sweep of bandwidths and for
   mpc1-robust over a sweep of its move weights (R scaled on every axis but roll's; the
   preset's R as written, the campaign's vehicle being the one it was tuned on). Printed:
   the median and worst RMS 3-D position error while following (mm).
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.optimize import minimize

import auv_hil  # noqa: F401  (pins BLAS threads)
from auv_hil.controllers.tuning import MPC1_ROBUST, PIDTuning
from auv_hil.model.scenario import load_scenario
from auv_hil.offline import tracking as tr

PID_BANDWIDTHS = (3.0, 4.0, 6.0, 8.0, 10.0)     # rad/s
R_SCALES = (0.25, 0.5, 1.0, 2.0, 4.0)


def static_floor_mm(Ts: float, sigma_p: float, sigma_v: float, kp: float,
                    kd: float) -> float:
    """The RMS 3-D position error (mm) of the loop in the module docstring, the same sigmas on
    x, y and z; inf if unstable."""
    A0 = np.array([[1.0, Ts], [0.0, 1.0]])
    B = np.array([[Ts * Ts / 2.0], [Ts]])
    K = np.array([[kp, kd]])
    A = A0 - B @ K
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return float("inf")
    W = B @ K @ np.diag([sigma_p ** 2, sigma_v ** 2]) @ K.T @ B.T
    X = solve_discrete_lyapunov(A, W)
    return float(np.sqrt(3.0 * X[0, 0]) * 1e3)


def best_static_floor_mm(Ts: float, sigma_p: float, sigma_v: float) -> tuple[float, float,
                                                                              float]:
    """The least floor over the gains (kp 1/s^2, kd 1/s), from a few starts: (mm, kp, kd)."""
    best = (float("inf"), 0.0, 0.0)
    for start in ((1.0, 2.0), (36.0, 12.0), (100.0, 20.0)):
        r = minimize(lambda k: static_floor_mm(Ts, sigma_p, sigma_v, *k), start,
                     method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-6})
        if r.fun < best[0]:
            best = (float(r.fun), float(r.x[0]), float(r.x[1]))
    return best


def measured(n: int, controller: str, overrides: dict) -> dict[str, tuple[float, float]]:
    """Scenario -> (median, worst) RMS position error (mm) on the lines and circles."""
    cases = [replace(c, overrides=tuple(overrides.items()))
             for c in tr.build_cases(n, [controller])
             if c.mode == "given" and c.kind in ("line", "circle")]
    if not cases:
        raise SystemExit(f"noise_floor: the first {n} docks hold no line or circle")
    runs = tr.execute(cases)
    out = {}
    for sc in tr.SCENARIOS:
        e = np.array([r["rms_pos_mm"] for r in runs if r["scenario"] == sc])
        out[sc] = (float(np.median(e)), float(e.max()))
    return out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    pid = PIDTuning()
    print(f"| INS | pid-dp's gains (w {pid.bandwidth:g}, zeta {pid.zeta:g}) mm "
          "| least over the gains mm (kp, kd) |")
    print("|---|---|---|")
    for name in tr.SCENARIOS:
        sc = load_scenario(name)
        sigma = np.asarray(sc.ins_sigma, float)
        if np.ptp(sigma[0:3]) > 0 or np.ptp(sigma[6:9]) > 0:
            raise SystemExit(f"noise_floor: {name}'s INS sigmas differ between axes")
        sp, sv = float(sigma[0]), float(sigma[6])
        w = pid.bandwidth
        f = static_floor_mm(sc.Ts, sp, sv, w * w, 2.0 * pid.zeta * w)
        b, kp, kd = best_static_floor_mm(sc.Ts, sp, sv)
        print(f"| {name} | {f:.3f} | {b:.3f} ({kp:.1f}, {kd:.1f}) |")
    print()
    print("| controller | setting | " + " | ".join(f"{s} median / worst mm"
                                                  for s in tr.SCENARIOS) + " |")
    print("|---|---|" + "---|" * len(tr.SCENARIOS))
    rows = [("pid-dp", f"w {w:g}", {"bandwidth": w}) for w in PID_BANDWIDTHS]
    rows += [("mpc1-robust", f"R x {s:g}",
              {"R": tuple(r * (1.0 if i == 3 else s) for i, r in enumerate(MPC1_ROBUST.R))})
             for s in R_SCALES]
    for ctrl, label, ov in rows:
        m = measured(n, ctrl, ov)
        print(f"| {ctrl} | {label} | " + " | ".join(f"{a:.3f} / {b:.3f}"
                                                    for a, b in m.values()) + " |", flush=True)


if __name__ == "__main__":
    main()
