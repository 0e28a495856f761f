"""The controller interface shared by the offline runner and the bridge service.

A controller is built from a vehicle model, the control period Ts (s) and a tuning; it sees only
arrays: ``step(t, eta_meas, nu_meas, eta_ref) -> tau`` with eta in NED (m, rad), nu in body FRD
(m/s, rad/s) and tau = [X Y Z K M N] in body FRD (N, N m). It never sees a transport, a file or a
clock of its own: ``t`` is the time of the measurement, given by the caller.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from auv_hil.model.dynamics import Model


@dataclass
class StepInfo:
    """Diagnostics of the last step: wall times (us), QP status and iterations, fallback flag."""

    step_us: float = 0.0
    solve_us: float = 0.0
    status: str = "not run"
    iterations: int = 0
    fallback: bool = False
    saturated: bool = False


class Controller(ABC):
    """Base class: keeps tau_{k-1}, the QP failure count and the last :class:`StepInfo`."""

    name = "controller"

    def __init__(self, model: Model, Ts: float) -> None:
        if not Ts > 0:
            raise ValueError(f"Ts must be > 0, got {Ts}")
        self.model, self.Ts = model, float(Ts)
        self.info = StepInfo()
        self.qp_failures = 0
        self.tau_prev = np.zeros(6)

    def reset(self) -> None:
        """Forget all history (previous wrench, previous measurement, estimator state)."""
        self.info = StepInfo()
        self.tau_prev = np.zeros(6)
        self._reset()

    @abstractmethod
    def _reset(self) -> None: ...

    @abstractmethod
    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray,
              eta_ref: np.ndarray) -> np.ndarray: ...

    def step(self, t: float, eta_meas: np.ndarray, nu_meas: np.ndarray,
             eta_ref: np.ndarray) -> np.ndarray:
        """One control period: measured (eta, nu) and the reference -> wrench tau (6,)."""
        t0 = time.perf_counter()
        eta = np.asarray(eta_meas, float)
        nu = np.asarray(nu_meas, float)
        ref = np.asarray(eta_ref, float)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu)) and np.all(np.isfinite(ref))):
            raise ValueError("controller input must be finite (eta, nu, eta_ref)")
        try:
            tau = self._step(float(t), eta, nu, ref)
        except (ArithmeticError, ValueError) as exc:  # LinAlgError is a ValueError
            # a numerical failure (singular kinematics, a Riccati equation without a
            # stabilising solution, ...) is handled like a failed QP: hold tau_{k-1}, count it
            tau = np.full(6, np.nan)
            self.info.status = f"numerical failure: {exc}"
            self.qp_failures += 1
        if not np.all(np.isfinite(tau)):  # never hand out a NaN wrench
            tau = self.tau_prev.copy()
            self.info.fallback = True
        self.tau_prev = tau
        self.info.step_us = (time.perf_counter() - t0) * 1e6
        return tau.copy()

    def _solve(self, qp, H, f, A, lo, hi):
        """Run the QP, time it, record status; returns the solution or None (failure counted)."""
        t0 = time.perf_counter()
        res = qp.solve(H, f, A, lo, hi)
        self.info.solve_us = (time.perf_counter() - t0) * 1e6
        self.info.status, self.info.iterations = res.status, res.iterations
        self.info.fallback = not res.ok
        if not res.ok:
            self.qp_failures += 1
        return res.z


class PredictiveController(Controller):
    """Shared set-up of the three MPCs: weights, horizons, input limits, the QP backend (N pitch
    rows plus the limit rows) and the packed model for the compiled paths."""

    def __init__(self, model: Model, Ts: float, tuning, fast: bool = True,
                 input_limits: bool = True) -> None:
        from auv_hil.controllers.condense import InputConstraints
        from auv_hil.controllers.qp import make_qp
        from auv_hil.controllers.tuning import diag6
        from auv_hil.model.compiled import pack_model

        super().__init__(model, Ts)
        self.fast = fast
        self.tuning = t = tuning
        if not (1 <= t.Nu <= t.N):
            raise ValueError(f"need 1 <= Nu <= N, got N = {t.N}, Nu = {t.Nu}")
        self.Q, self.R = diag6(t.Q), diag6(t.R)
        self.Rbar = np.kron(np.eye(t.Nu), self.R)
        self.nz = 6 * t.Nu
        lim = t.limits if input_limits else None
        self.limits = InputConstraints(t.Nu, lim.tau_max if lim else None,
                                       lim.dtau_max if lim else None)
        self.qp = make_qp(t.qp, self.nz, t.N + self.limits.rows)
        self._packed = pack_model(model)
        self._qd = np.ascontiguousarray(np.diag(self.Q))
        self._rd = np.ascontiguousarray(np.diag(self.R))
