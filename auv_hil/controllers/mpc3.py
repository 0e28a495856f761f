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
weighting the terminal error [eta_{k+N} - ybar; nu_{k+N-1}].
"""

from __future__ import annotations

import numpy as np

from ..dynamics import Model, coriolis_a, coriolis_rb, damping, restoring
from ..kinematics import J
from .base import Controller
from .condense import condensed_cost
from .qp import make_qp
from .riccati import dare
from .tuning import MPC3_PAPER, MPCTuning, diag6


def partial_prediction(Hk: np.ndarray, N: int, Nu: int):
    """eta_{k+i} = eta_k + i Hk nu_{k-1} + sum_{l<min(i,Nu)} (i-l) Hk dnu_l, i = 1..N.

    Returns (Gamma 6N x 6Nu, V 6N x 6 = [i Hk]) and the terminal-velocity rows GammaV (6 x 6Nu).
    """
    Gamma = np.zeros((6 * N, 6 * Nu))
    V = np.zeros((6 * N, 6))
    for i in range(1, N + 1):
        r = slice(6 * (i - 1), 6 * i)
        V[r] = i * Hk
        for j in range(min(i, Nu)):
            Gamma[r, 6 * j:6 * j + 6] = (i - j) * Hk
    GammaV = np.tile(np.eye(6), (1, Nu))
    return Gamma, V, GammaV


class MPC3(Controller):
    """Zhang et al. partial velocity form with the intermediate force law."""

    name = "mpc3"

    def __init__(self, model: Model, Ts: float, tuning: MPCTuning = MPC3_PAPER) -> None:
        super().__init__(model, Ts)
        self.tuning = t = tuning
        self.Q, self.R = diag6(t.Q), diag6(t.R)
        self.Rbar = np.kron(np.eye(t.Nu), self.R)
        self.nz = 6 * t.Nu
        self.qp = make_qp(t.qp, self.nz, t.N)
        self._reset()

    def _reset(self) -> None:
        self.nu_cmd = np.zeros(6)

    def terminal_weight(self, Hk: np.ndarray) -> np.ndarray:
        """12x12 weight on [eta - ybar; nu]: DARE of (A_s, B_s), or p * blkdiag(I, 0)."""
        if self.tuning.P == "dare":
            As = np.block([[np.eye(6), Hk], [np.zeros((6, 6)), np.eye(6)]])
            Bs = np.vstack((Hk, np.eye(6)))
            Qs = np.zeros((12, 12))
            Qs[:6, :6] = self.Q
            return dare(As, Bs, Qs, self.R)
        P = np.zeros((12, 12))
        P[:6, :6] = float(self.tuning.P) * np.eye(6)
        return P

    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        tn = self.tuning
        Hk = J(eta, self.model.pitch_margin) * self.Ts
        G, V, GV = partial_prediction(Hk, tn.N, tn.Nu)
        free = np.tile(eta, tn.N) + V @ self.nu_cmd
        e = free - np.tile(eta_ref, tn.N)
        GT = np.vstack((G[-6:], GV))
        eT = np.concatenate((e[-6:], self.nu_cmd))
        Hq, fq = condensed_cost(G, e, GT, eT, self.Q, self.terminal_weight(Hk), self.Rbar)
        th = tn.theta_max
        z = self._solve(self.qp, Hq, fq, G[4::6], -th - free[4::6], th - free[4::6])
        dnu = np.zeros(6) if z is None else z[:6]
        nu_cmd = self.nu_cmd + dnu
        m = self.model
        CD = coriolis_rb(m, nu_cmd) + coriolis_a(m, nu_cmd) + damping(m, nu_cmd)
        tau = m.M @ dnu / self.Ts + CD @ nu_cmd + restoring(m, eta)
        self.nu_cmd = nu_cmd
        return tau
