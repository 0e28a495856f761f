"""Discrete LPV prediction model of the paper, eqs. (3)-(4) and (13)-(14).

    eta_{k+1} = eta_k + J_k nu_k Ts                         (3)
    nu_{k+1}  = A_k nu_k + B tau_k + w_k                    (4), (13)
    A_k = I - M^-1 (C(nu_k) + D(nu_k)) Ts,  B = M^-1 Ts,  w_k = -M^-1 g(eta_k) Ts,  H_k = J_k Ts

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
