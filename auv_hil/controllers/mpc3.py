"""MPC3: the partial velocity-form LPV-MPC of Zhang et al. (2019), as compared in the paper.

Kinematic prediction model on s_k = [eta_k; nu_{k-1}] with the velocity move dnu as decision:

    eta_{k+1} = eta_k + J_k Ts (nu_{k-1} + dnu_k),   nu_k = nu_{k-1} + dnu_k      (eq. 3)

nu_{k-1} is the previously *commanded* velocity: the manipulated variable of the partial form.
The commanded velocity nu_cmd = nu_{k-1} + dnu_{k|k} becomes a wrench through the intermediate
force law of the dynamic model (paper eq. 4 solved for tau, evaluated at the commanded velocity):

    tau_k = M dnu / Ts + (C(nu_cmd) + D(nu_cmd)) nu_cmd + g(eta_k)

The force law knows nothing of the current, so under a current the vehicle's velocity differs
from the command and a steady offset remains (Gonzalez et al. 2008). Tuning (Table 1): Q = I,
R = 20 I on dnu, P from the DARE of the frozen pair (A_s, B_s) with state weight blkdiag(Q, 0),
weighting the terminal error [eta_{k+N} - ybar; nu_{k+N-1}]. When the QP fails the move is
dnu = 0: the commanded velocity is held and the force law is evaluated at it.
"""

from __future__ import annotations

import numpy as np

from auv_hil.controllers.base import PredictiveController, reference_horizon
from auv_hil.controllers.condense import condensed_cost
from auv_hil.controllers.riccati import dare
from auv_hil.controllers.tuning import MPC3_PAPER, MPCTuning
from auv_hil.model.dynamics import Model, coriolis_a, coriolis_rb, damping, restoring
from auv_hil.model.kinematics import J


def partial_prediction(Hk: np.ndarray, N: int, Nu: int):
    """eta_{k+i} = eta_k + i Hk nu_{k-1} + sum_{l<min(i,Nu)} (i-l) Hk dnu_l, i = 1..N.

    Returns (Gamma 6N x 6Nu, V 6N x 6 = [i Hk]) and the terminal-velocity rows GammaV (6 x 6Nu).
    """
    i = np.arange(1, N + 1)[:, None]
    Gamma = np.kron(np.maximum(i - np.arange(Nu)[None, :], 0), Hk)
    V = np.kron(i, Hk)
    GammaV = np.tile(np.eye(6), (1, Nu))
    return Gamma, V, GammaV


class MPC3(PredictiveController):
    """Zhang et al. partial velocity form with the intermediate force law."""

    name = "mpc3"

    def __init__(self, model: Model, Ts: float, tuning: MPCTuning = MPC3_PAPER,
                 kernels: str = "compiled") -> None:
        # the decision variable is a velocity move: wrench limits do not apply to it
        super().__init__(model, Ts, tuning, kernels, input_limits=False)
        self._reset()

    def _reset(self) -> None:
        self.nu_cmd = np.zeros(6)
        self._P: np.ndarray | None = None

    def terminal_weight(self, Hk: np.ndarray) -> np.ndarray:
        """12x12 weight on [eta - ybar; nu]: DARE of (A_s, B_s), or p * blkdiag(I, 0).

        Fast path: Newton-Kleinman warm-started from the last step's P (exact to rounding),
        scipy's solver when it does not converge; reference: scipy's solver every step."""
        if self.tuning.P == "dare":
            As = np.block([[np.eye(6), Hk], [np.zeros((6, 6)), np.eye(6)]])
            Bs = np.vstack((Hk, np.eye(6)))
            Qs = np.zeros((12, 12))
            Qs[:6, :6] = self.Q
            if self.kernels == "compiled" and self._P is not None:
                from auv_hil.controllers.compiled import dare_newton
                P, ok = dare_newton(As, Bs, Qs, self.R, self._P)
                if ok:
                    self._P = P
                    return P
            self._P = dare(As, Bs, Qs, self.R)
            return self._P
        P = np.zeros((12, 12))
        P[:6, :6] = float(self.tuning.P) * np.eye(6)
        return P

    def _kinematics(self, eta: np.ndarray) -> np.ndarray:
        """H_k = J(eta_k) Ts (eq. 3); the pitch singularity raises ``NumericalError``."""
        if self.kernels == "compiled":
            from auv_hil.model.compiled import kinematics
            Jm = np.empty((6, 6))
            if kinematics(self._packed, eta, Jm):
                return Jm * self.Ts
        return J(eta, self.model.pitch_margin) * self.Ts  # reference, or its clear pitch error

    def _force_law(self, eta: np.ndarray, dnu: np.ndarray, nu_cmd: np.ndarray) -> np.ndarray:
        """tau = M dnu / Ts + (C_RB + C_A + D)(nu_cmd) nu_cmd + g(eta) (N, N m)."""
        m = self.model
        if self.kernels == "compiled":
            from auv_hil.controllers.compiled import cd_matrix
            CD = cd_matrix(self._packed, nu_cmd)
        else:
            CD = coriolis_rb(m, nu_cmd) + coriolis_a(m, nu_cmd) + damping(m, nu_cmd)
        return m.M @ dnu / self.Ts + CD @ nu_cmd + restoring(m, eta)

    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        tn = self.tuning
        Hk = self._kinematics(eta)
        refs = reference_horizon(eta_ref, tn.N)
        if self.kernels == "compiled":
            from auv_hil.controllers.compiled import partial_build
            Hq, fq, Ac, lo, hi = partial_build(
                Hk, eta, self.nu_cmd, refs, self._qd, self.terminal_weight(Hk), self._rd,
                tn.N, tn.Nu, tn.theta_max)
        else:
            G, V, GV = partial_prediction(Hk, tn.N, tn.Nu)
            free = np.tile(eta, tn.N) + V @ self.nu_cmd
            e = free - refs.ravel()
            GT = np.vstack((G[-6:], GV))
            eT = np.concatenate((e[-6:], self.nu_cmd))
            Hq, fq = condensed_cost(G, e, GT, eT, self.Q, self.terminal_weight(Hk), self.Rbar)
            th = tn.theta_max
            Ac, lo, hi = G[4::6], -th - free[4::6], th - free[4::6]
        z = self._solve(self.qp, Hq, fq, Ac, lo, hi)
        dnu = np.zeros(6) if z is None else z[:6]
        nu_cmd = self.nu_cmd + dnu
        tau = self._force_law(eta, dnu, nu_cmd)
        self.nu_cmd = nu_cmd
        return tau
