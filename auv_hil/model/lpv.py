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


def _coriolis_basis(model: Model) -> np.ndarray:
    """C(e_i) = C_RB(e_i) + C_A(e_i) for the unit velocities e_i (6, 6, 6): C is linear in nu,
    so C(nu) = sum_i nu_i C(e_i) and d[C(nu) nu]/dnu = C(nu) + [C(e_1) nu ... C(e_6) nu].
    Kept on the model (it is immutable in use)."""
    basis = getattr(model, "_coriolis_basis", None)
    if basis is None:
        eye = np.eye(6)
        basis = np.array([coriolis_rb(model, e) + coriolis_a(model, e) for e in eye])
        object.__setattr__(model, "_coriolis_basis", basis)
    return basis


def jacobian_A(model: Model, nu: np.ndarray, Ts: float) -> np.ndarray:
    """A_k^J of (13J) at nu_k (body m/s, rad/s) for sample time Ts (s): the Coriolis terms'
    Jacobian exactly from their basis (they are bilinear in nu), the damping's term by term as
    the central difference of step ``JAC_STEP`` gives it (exact for the quadratic terms away
    from zero speed). The compiled twin (``controllers.compiled.jacobian_A``) takes it the same
    way; they agree to rounding."""
    nu = np.asarray(nu, float)
    T = _coriolis_basis(model)
    Jf = np.tensordot(nu, T, axes=1) + np.einsum("iab,b->ai", T, nu)
    # damping: D(nu) nu = -[lin_i nu_i + c |x| x ...] (``dynamics.damping``); the central
    # difference of |x| x is g(x) below (2 |x| away from zero, as the compiled twin takes it)
    h = JAC_STEP
    g = (np.abs(nu + h) * (nu + h) - np.abs(nu - h) * (nu - h)) / (2.0 * h)
    dm = model.dmp
    Jd = np.diag(np.asarray(model.lin, float)).copy()
    Jd[0, 0] += dm["Xuu"] * g[0]
    Jd[1, 1] += dm["Yvv"] * g[1]
    Jd[1, 5] += dm["Yrr"] * g[5]
    Jd[2, 2] += dm["Zww"] * g[2]
    Jd[2, 4] += dm["Zqq"] * g[4]
    Jd[3, 3] += dm["Kpp"] * g[3]
    Jd[4, 2] += dm["Mww"] * g[2]
    Jd[4, 4] += dm["Mqq"] * g[4]
    Jd[5, 1] += dm["Nvv"] * g[1]
    Jd[5, 5] += dm["Nrr"] * g[5]
    Jf -= Jd
    return np.eye(6) - model.Minv @ Jf * Ts
