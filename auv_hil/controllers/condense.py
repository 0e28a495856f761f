"""Condensed quadratic cost shared by the three predictive controllers (paper eqs. 21-22).

Stage outputs y_{k+i|k} = e_i + Gamma_i U for i = 1..N (6 rows each, e = free response minus
reference), a terminal vector zT = eT + GammaT U weighted by PT, and input moves weighted by
Rbar = blkdiag(R, ..., R):

    V = sum_{i=1}^{N-1} ||y_{k+i|k} - ybar||_Q^2 + ||zT||_PT^2 + ||U||_Rbar^2
      = 1/2 U^T H U + f^T U + const,   H = 2 (Gamma^T Qbar Gamma + GammaT^T PT GammaT + Rbar),
                                       f = 2 (Gamma^T Qbar e + GammaT^T PT eT).
"""

from __future__ import annotations

import numpy as np


def condensed_cost(Gamma: np.ndarray, e: np.ndarray, GammaT: np.ndarray, eT: np.ndarray,
                   Q: np.ndarray, PT: np.ndarray,
                   Rbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hessian H and gradient f of the condensed QP; Q is the 6x6 stage weight (applied to the
    first N-1 output blocks of Gamma/e; the N-th block is priced by the terminal term)."""
    n_stage = Gamma.shape[0] - 6
    G = Gamma[:n_stage].reshape(-1, 6, Gamma.shape[1])          # (N-1, 6, nz)
    QG = np.einsum("ab,ibz->iaz", Q, G)
    H = np.einsum("iaz,iay->zy", G, QG)
    f = np.einsum("iaz,ia->z", QG, e[:n_stage].reshape(-1, 6))
    PG = PT @ GammaT
    H = 2.0 * (H + GammaT.T @ PG + Rbar)
    f = 2.0 * (f + PG.T @ eT)
    return 0.5 * (H + H.T), f


class InputConstraints:
    """Optional wrench and wrench-rate limits on U = [dtau_0; ...; dtau_{Nu-1}] as QP rows.

    tau_{k+j} = tau_{k-1} + sum_{l<=j} dtau_l must lie in [-tau_max, tau_max];
    each dtau_j in [-dtau_max, dtau_max].
    """

    def __init__(self, Nu: int, tau_max=None, dtau_max=None) -> None:
        self.Nu = Nu
        self.tau_max = None if tau_max is None else np.asarray(tau_max, float)
        self.dtau_max = None if dtau_max is None else np.asarray(dtau_max, float)
        nz = 6 * Nu
        rows, self._A = 0, []
        if self.tau_max is not None:
            self._A.append(np.kron(np.tril(np.ones((Nu, Nu))), np.eye(6)))
            rows += nz
        if self.dtau_max is not None:
            self._A.append(np.eye(nz))
            rows += nz
        self.rows = rows
        self.A = np.vstack(self._A) if self._A else np.zeros((0, nz))

    def bounds(self, tau_prev: np.ndarray,
               moves: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the rows given the last applied wrench; ``moves`` (>= Nu,
        6): known moves added to the variables' (MPC1's feed-forward), which the bounds
        make room for."""
        lo, hi = [], []
        m = None if moves is None else np.asarray(moves, float)[:self.Nu].ravel()
        if self.tau_max is not None:
            tm, tp = np.tile(self.tau_max, self.Nu), np.tile(tau_prev, self.Nu)
            if m is not None:
                tp = tp + np.cumsum(m.reshape(self.Nu, 6), axis=0).ravel()
            lo.append(-tm - tp)
            hi.append(tm - tp)
        if self.dtau_max is not None:
            dm = np.tile(self.dtau_max, self.Nu)
            off = 0.0 if m is None else m
            lo.append(-dm - off)
            hi.append(dm - off)
        if not lo:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(lo), np.concatenate(hi)

    def saturated(self, tau: np.ndarray) -> bool:
        """True when tau sits on a wrench limit."""
        return self.tau_max is not None and bool(
            np.any(np.abs(tau) >= self.tau_max * (1 - 1e-9)))
