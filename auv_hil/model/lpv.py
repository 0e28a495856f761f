"""Discrete LPV prediction model of the paper, eqs. (3)-(4) and (13)-(14).

    eta_{k+1} = eta_k + J_k nu_k Ts                         (3)
    nu_{k+1}  = A_k nu_k + B tau_k + w_k                    (4), (13)
    A_k = I - M^-1 (C(nu_k) + D(nu_k)) Ts,  B = M^-1 Ts,  w_k = -M^-1 g(eta_k) Ts,  H_k = J_k Ts

The velocity form (16) moves dnu_{k+1} = A_k dnu_k + B dtau_k. With the factored A_k of (13) that
drops the change of C(nu) + D(nu) with nu: the increment of (C(nu) + D(nu)) nu is, to first order,
its Jacobian times dnu, not (C(nu_k) + D(nu_k)) dnu. The two differ where the factoring puts a
velocity in another axis's column. For a CG at the CB, the roll row of C_RB + C_A holds
(m + M_A[2,2]) w in the sway column and -(m + M_A[1,1]) v in the heave column; they cancel in
C(nu) nu when M_A[1,1] = M_A[2,2] (the Naminow-D's 230 kg each), but A_k keeps the first. With
the Naminow-D's light roll axis (I_x + K_pdot), a heave of 0.3 m/s then gives A_k a sway-to-roll
coupling of -1.8 per period, which the hull does not have. MPC1 on that model pushes in sway to
steer it: following a dock heaving 0.3 m at 0.19 Hz it asked for up to 700 N of sway and rolled
the hull 25 mrad at each turn of the heave; on A_k^J, 22 N and 0.1 mrad. ``jacobian_A`` gives
the linearisation:

    A_k^J = I - M^-1 Ts d[(C(nu) + D(nu)) nu]/d nu |_{nu_k}                      (13J)

The controller does not know the current, so C = C_RB + C_A and D are evaluated at nu_k itself.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from auv_hil.model.dynamics import Model, coriolis_a, coriolis_rb, damping, restoring
from auv_hil.model.kinematics import J


class LPVMatrices(NamedTuple):
    """A_k (6x6), B (6x6), w_k (6,), H_k (6x6) of eqs. (13)-(14)."""

    A: np.ndarray
    B: np.ndarray
    w: np.ndarray
    H: np.ndarray


def lpv_matrices(model: Model, eta: np.ndarray, nu: np.ndarray, Ts: float) -> LPVMatrices:
    """Evaluate the paper's LPV matrices at the measured (eta_k, nu_k) for sample time Ts (s)."""
    CD = coriolis_rb(model, nu) + coriolis_a(model, nu) + damping(model, nu)
    A = np.eye(6) - model.Minv @ CD * Ts
    B = model.Minv * Ts
    w = -model.Minv @ restoring(model, eta) * Ts
    H = J(eta, model.pitch_margin) * Ts
    return LPVMatrices(A, B, w, H)


JAC_STEP = 1e-6
"""Central-difference step of ``jacobian_A`` (m/s, rad/s)."""


def jacobian_A(model: Model, nu: np.ndarray, Ts: float) -> np.ndarray:
    """A_k^J of (13J) at nu_k (body m/s, rad/s) for sample time Ts (s), by central differences:
    exact for the Coriolis terms (bilinear in nu) and for the quadratic damping away from zero
    speed."""
    def f(v: np.ndarray) -> np.ndarray:
        return (coriolis_rb(model, v) + coriolis_a(model, v) + damping(model, v)) @ v

    Jf = np.empty((6, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = JAC_STEP
        Jf[:, i] = (f(nu + e) - f(nu - e)) / (2.0 * JAC_STEP)
    return np.eye(6) - model.Minv @ Jf * Ts
