"""MPC2: the Kalman-filter LPV-MPC benchmark of Uchihori et al. (2021), paper eqs. (5)-(12).

State xi = [eta; nu] (NED m, rad; body m/s, rad/s). Model (5)-(8), (10):

    xi_{k+1} = E_k xi_k + F tau_k + d_k,   E_k = [[I, J_k Ts], [0, A_k]],  F = [0; M^-1 Ts],
    d_k = d^n_k + d^u_k,  d^n_k = [0; -M^-1 g(eta_k) Ts]

A time-varying Kalman filter (FilterPy ``KalmanFilter``; F and B replaced every step with
E_{k-1} and F) estimates xi from the measured output y_k = G xi_k = eta_k, exactly as eq. (11)
writes its correction L_k (y_k - G xi_k) (``kf_measure = "pose"``; ``"full"`` feeds all 12 INS
channels instead, which the paper does not do); the unknown
disturbance of eq. (12) is the filter's correction, d^u_k = xi_k|k - xi_k|k-1, and is held
constant over the horizon together with d^n_k. As in the authors' re-implementation the decision
variable is the move dtau (penalised by R), tau_{k+j} = tau_{k-1} + sum_{l<=min(j,Nu-1)} dtau_l,
and the filter uses process / measurement covariances kf_q I = 100 I and kf_r I = 1000 I.

Reading of Table 1's output weight "(1, 1, 1)": equal relative weights on every output, at the
same absolute scale as MPC1's Q (1000 I), with the terminal weight P = 1e5 I on the output error
at k+N. Read literally as Q = I, MPC2 is 39 % (x) and 43 % (y) slower than the paper's own MPC2
row -- a benchmark tuned to lose; the README shows the sweep over the scale (1 ... 2000) and why
1000 is the closest reading (x -12 %, y +14 % of the paper's 80.6 / 78.7 mm).
"""

from __future__ import annotations

import numpy as np

from auv_hil.controllers.base import PredictiveController, reference_horizon
from auv_hil.controllers.condense import condensed_cost
from auv_hil.controllers.tuning import MPC2_PAPER, MPCTuning
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model, restoring
from auv_hil.model.lpv import lpv_matrices


def kf_model(model: Model, eta: np.ndarray, nu: np.ndarray, Ts: float,
             packed: np.ndarray | None = None):
    """E_k (12x12), F (12x6) and d^n_k (12,) of eqs. (7), (8), (10) at (eta, nu), Ts in s.

    Without ``packed`` this is the numpy reference (``lpv.lpv_matrices``); with ``packed``
    (``auv_hil.model.compiled.pack_model(model)``) A_k and H_k come from the compiled kernels
    (the pitch singularity then still raises the reference's clear error)."""
    if packed is not None:
        from auv_hil.controllers.compiled import lpv_AH
        A, H, ok = lpv_AH(packed, eta, nu, Ts)
        if not ok:
            return kf_model(model, eta, nu, Ts)
        B = model.Minv * Ts
        w = -model.Minv @ restoring(model, eta) * Ts
    else:
        A, B, w, H = lpv_matrices(model, eta, nu, Ts)
    E = np.eye(12)
    E[:6, 6:] = H
    E[6:, 6:] = A
    F = np.zeros((12, 6))
    F[6:] = B
    dn = np.zeros(12)
    dn[6:] = w
    return E, F, dn


def xi_prediction(E: np.ndarray, F: np.ndarray, N: int, Nu: int):
    """Stacked outputs y_{k+i} = eta part of xi_{k+i}, i = 1..N, as
    Y = Phi xi_k + Theta c + Gamma U where c = F tau_{k-1} + d is the constant input term.
    Returns (Phi 6N x 12, Theta 6N x 12, Gamma 6N x 6Nu)."""
    pows = [np.eye(12)]
    for _ in range(N):
        pows.append(E @ pows[-1])
    T = [np.zeros((12, 12))]
    for i in range(N):
        T.append(T[-1] + pows[i])
    Phi = np.vstack([pows[i][:6] for i in range(1, N + 1)])
    Theta = np.vstack([T[i][:6] for i in range(1, N + 1)])
    TF = [T[m][:6] @ F for m in range(N + 1)]
    Gamma = np.zeros((6 * N, 6 * Nu))
    for i in range(1, N + 1):
        for j in range(min(i, Nu)):
            # dtau_j acts on tau_{k+j..k+i-1}; the last move is held to the horizon's end
            Gamma[6 * (i - 1):6 * i, 6 * j:6 * j + 6] = TF[i - j]
    return Phi, Theta, Gamma


class MPC2(PredictiveController):
    """Uchihori et al. LPV-MPC with a time-varying Kalman filter and the eq. (12) disturbance."""

    name = "mpc2"

    def __init__(self, model: Model, Ts: float, tuning: MPCTuning = MPC2_PAPER,
                 kernels: str = "compiled") -> None:
        if tuning.P == "dare":
            raise ConfigError("MPC2 uses a fixed terminal weight P = p I (Table 1: 1e5 I)")
        super().__init__(model, Ts, tuning, kernels)
        self.pose_only = tuning.kf_measure == "pose"
        self.PT = float(tuning.P) * np.eye(6)
        self._reset()

    def _reset(self) -> None:
        nz = 6 if self.pose_only else 12
        # imported here: filterpy pulls in scipy.stats (~0.4 s), which no other controller needs
        from filterpy.kalman import KalmanFilter
        kf = KalmanFilter(dim_x=12, dim_z=nz, dim_u=6)
        kf.H = np.eye(12)[:nz]
        kf.Q = self.tuning.kf_q * np.eye(12)
        kf.R = self.tuning.kf_r * np.eye(nz)
        self.kf = kf
        self.started = False
        self.d_u = np.zeros(12)
        self._E_prev: np.ndarray | None = None

    def estimate(self, eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """Filter step (eq. 11) with the new measurement; sets the eq. (12) disturbance."""
        z = eta.copy() if self.pose_only else np.concatenate((eta, nu))
        kf = self.kf
        if not self.started:
            kf.x = np.concatenate((eta, nu))
            kf.P = self.tuning.kf_r * np.eye(12)
            self.d_u = np.zeros(12)
            self.started = True
            return kf.x.copy()
        E, F, _ = kf_model(self.model, kf.x[:6], kf.x[6:], self.Ts, self._packed)
        kf.F, kf.B = E, F
        # F (tau - g) Ts-scaled = F tau + d^n: the known restoring term enters through u
        kf.predict(u=self.tau_prev - restoring(self.model, kf.x[:6]))
        prior = kf.x.copy()
        kf.update(z)
        self.d_u = kf.x - prior
        return kf.x.copy()

    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        tn = self.tuning
        xi = self.estimate(eta, nu)
        E, F, dn = kf_model(self.model, xi[:6], xi[6:], self.Ts, self._packed)
        c = F @ self.tau_prev + dn + self.d_u
        lo_u, hi_u = self.limits.bounds(self.tau_prev)
        refs = reference_horizon(eta_ref, tn.N)
        if self.kernels == "compiled":
            from auv_hil.controllers.compiled import xi_build
            Hq, fq, thr, lo_t, hi_t = xi_build(E, F, xi, c, refs, self._qd, float(tn.P),
                                               self._rd, tn.N, tn.Nu, tn.theta_max)
        else:
            Phi, Theta, G = xi_prediction(E, F, tn.N, tn.Nu)
            free = Phi @ xi + Theta @ c
            e = free - refs.ravel()
            Hq, fq = condensed_cost(G, e, G[-6:], e[-6:], self.Q, self.PT, self.Rbar)
            th = tn.theta_max
            thr, lo_t, hi_t = G[4::6], -th - free[4::6], th - free[4::6]
        Ac = np.vstack((thr, self.limits.A))
        lo = np.concatenate((lo_t, lo_u))
        hi = np.concatenate((hi_t, hi_u))
        z = self._solve(self.qp, Hq, fq, Ac, lo, hi)
        tau = self.tau_prev + (np.zeros(6) if z is None else z[:6])
        self.info.saturated = self.limits.saturated(tau)
        return tau
