"""The controller interface shared by the offline runner and the bridge service.

A controller is built from a vehicle model, the control period Ts (s) and a tuning; it sees only
arrays: ``step(t, eta_meas, nu_meas, eta_ref, tau_applied=None) -> tau`` with eta in NED (m, rad),
nu in body FRD (m/s, rad/s) and tau = [X Y Z K M N] in body FRD (N, N m). It never sees a
transport, a file or a clock of its own: ``t`` is the time of the measurement, given by the caller.

tau_{k-1}, the wrench the velocity-form controllers build each increment on (tau_k = tau_{k-1}
+ dtau_k, paper eq. 23) and hold when a step fails, is the controller's own last output unless
the caller passes ``tau_applied``: the wrench the vehicle actually applied over the last period
(clipped or quantised by the link). Feeding the applied wrench back is the anti-windup of the
velocity form.

``eta_ref`` is the target (6,), held over the horizon as the paper holds ybar_k; the predictive
controllers also take a preview (N, 6): the reference at k+1 ... k+N (``reference_horizon``).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from auv_hil.controllers.condense import InputConstraints
from auv_hil.controllers.qp import QPResult, make_qp
from auv_hil.controllers.tuning import diag6
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model
from auv_hil.model.packing import check_kernels, pack_model

NUMERICAL_ERRORS: tuple[type[BaseException], ...] = (ArithmeticError, np.linalg.LinAlgError)
"""What a step treats as a numerical failure (held wrench, counted): ``NumericalError`` (an
ArithmeticError: singular kinematics, a non-finite model evaluation), the other ArithmeticErrors,
and ``LinAlgError`` (numpy, numba and scipy's ``solve_discrete_are`` without a stabilising
solution). Anything else, a ``ConfigError`` in particular, propagates."""


def reference_horizon(eta_ref: np.ndarray, N: int) -> np.ndarray:
    """The reference over the prediction horizon, (N, 6) C-contiguous: row i-1 is ybar_{k+i|k}.
    A (6,) target is held over the horizon (paper eq. 20: ybar_k); an (N, 6) array is a preview.
    Any other shape raises ValueError."""
    ref = np.asarray(eta_ref, float)
    if ref.shape == (6,):
        return np.ascontiguousarray(np.broadcast_to(ref, (N, 6)))
    if ref.shape == (N, 6):
        return np.ascontiguousarray(ref)
    raise ValueError(f"eta_ref must be (6,) or a preview ({N}, 6), got shape {ref.shape}")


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
    qp = None
    """The QP backend (``auv_hil.controllers.qp``); None for a controller that solves none."""

    def __init__(self, model: Model, Ts: float) -> None:
        if not Ts > 0:
            raise ConfigError(f"control period Ts must be > 0 s, got {Ts}")
        self.model, self.Ts = model, float(Ts)
        self.info = StepInfo()
        self.qp_failures = 0
        self._tau_prev = np.zeros(6)
        self._qp_fault: Callable[[], bool] | None = None
        self._att: np.ndarray | None = None   # the last continuous attitude (rad)

    @property
    def tau_prev(self) -> np.ndarray:
        """The last wrench this controller returned (N, N m; zero after a reset), a copy.
        Read-only: pass the applied wrench to :meth:`step` as ``tau_applied`` instead."""
        return self._tau_prev.copy()

    def reset(self) -> None:
        """Forget all history (previous wrench, previous measurement, estimator state). An
        injected QP failure (:meth:`inject_qp_failure`) stays installed."""
        self.info = StepInfo()
        self._tau_prev = np.zeros(6)
        self._att = None
        self._reset()

    def inject_qp_failure(self, active: Callable[[], bool] | None) -> None:
        """Fault injection: while ``active()`` is true every QP reports failure (status
        "injected failure") without being solved, and the step takes the controller's fallback
        for a failed QP, as for a real failure: ``info.fallback`` set, counted in
        ``qp_failures``, no move (MPC1, MPC2: tau_k = tau_{k-1}; MPC3: the commanded velocity
        is held, dnu = 0). ``None`` removes the injection. Raises :class:`ConfigError` for a
        controller that solves no QP."""
        if self.qp is None:
            raise ConfigError(f"controller {self.name!r} solves no QP: cannot inject QP failures")
        self._qp_fault = active

    @abstractmethod
    def _reset(self) -> None: ...

    @abstractmethod
    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray,
              eta_ref: np.ndarray) -> np.ndarray: ...

    def step(self, t: float, eta_meas: np.ndarray, nu_meas: np.ndarray, eta_ref: np.ndarray,
             tau_applied: np.ndarray | None = None) -> np.ndarray:
        """One control period: measured (eta, nu) at time t (s) and the reference eta_ref -> the
        wrench tau (6,). ``tau_applied``, when given, is the wrench applied over the last period
        and becomes tau_{k-1} in place of the last output. Non-finite inputs raise ValueError;
        a numerical failure (:data:`NUMERICAL_ERRORS`) holds tau_{k-1} and is counted in
        ``qp_failures``; any other exception propagates."""
        t0 = time.perf_counter()
        eta = np.asarray(eta_meas, float)
        nu = np.asarray(nu_meas, float)
        ref = np.asarray(eta_ref, float)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu)) and np.all(np.isfinite(ref))):
            raise ValueError("controller input must be finite (eta, nu, eta_ref)")
        if tau_applied is not None:
            applied = np.array(tau_applied, float)
            if applied.shape != (6,) or not np.all(np.isfinite(applied)):
                raise ValueError(f"tau_applied must be 6 finite numbers, got {tau_applied!r}")
            self._tau_prev = applied
        eta, ref = self._continuous(eta, ref)
        try:
            tau = self._step(float(t), eta, nu, ref)
        except NUMERICAL_ERRORS as exc:
            # a numerical failure (singular kinematics, a Riccati equation without a
            # stabilising solution, ...) is handled like a failed QP: hold tau_{k-1}, count it
            tau = np.full(6, np.nan)
            self.info.status = f"numerical failure: {exc}"
            self.qp_failures += 1
        if not np.all(np.isfinite(tau)):  # never hand out a NaN wrench
            tau = self._tau_prev.copy()
            self.info.fallback = True
        self._tau_prev = tau
        self.info.step_us = (time.perf_counter() - t0) * 1e6
        return tau.copy()

    def _continuous(self, eta: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The whole compass: the measured angles (phi, theta, psi; an INS reports them in
        (-pi, pi]) moved by whole turns to within pi of the last step's, so the attitude the
        controller sees is continuous across +-pi and the output increment y_k - y_{k-1} of a
        hull turning through the seam is its real turn; and each reference row's angles moved by
        whole turns to within pi of that attitude, so every error in the QP is the short way.
        Angles that need no turn are passed through untouched (bit for bit)."""
        two_pi = 2.0 * math.pi
        if self._att is not None:
            k = np.round((self._att - eta[3:]) / two_pi)
            if k.any():
                eta = eta.copy()
                eta[3:] += two_pi * k
        self._att = eta[3:].copy()
        k = np.round((eta[3:] - ref[..., 3:]) / two_pi)
        if k.any():
            ref = ref.copy()
            ref[..., 3:] += two_pi * k
        return eta, ref

    def _solve(self, qp, H, f, A, lo, hi):
        """Run the QP, time it, record status; returns the solution or None (failure counted)."""
        t0 = time.perf_counter()
        if self._qp_fault is not None and self._qp_fault():
            res = QPResult(None, "injected failure", 0, False)
        else:
            res = qp.solve(H, f, A, lo, hi)
        self.info.solve_us = (time.perf_counter() - t0) * 1e6
        self.info.status, self.info.iterations = res.status, res.iterations
        self.info.fallback = not res.ok
        if not res.ok:
            self.qp_failures += 1
        return res.z


class PredictiveController(Controller):
    """Shared set-up of the three MPCs: weights, horizons, input limits, the QP backend (N pitch
    rows plus the limit rows) and the packed model for the compiled paths.

    ``kernels="compiled"`` builds each QP with the compiled kernels
    (``auv_hil.controllers.compiled``); ``kernels="numpy"`` is the numpy reference: only
    ``auv_hil.model`` (lpv, dynamics, kinematics), the prediction matrices written out as in the
    paper, and scipy's DARE."""

    def __init__(self, model: Model, Ts: float, tuning, kernels: str = "compiled",
                 input_limits: bool = True) -> None:
        super().__init__(model, Ts)
        self.kernels = check_kernels(kernels)
        self.tuning = t = tuning
        if not (1 <= t.Nu <= t.N):
            raise ConfigError(f"need 1 <= Nu <= N, got N = {t.N}, Nu = {t.Nu}")
        self.Q, self.R = diag6(t.Q), diag6(t.R)
        self.Rbar = np.kron(np.eye(t.Nu), self.R)
        self.nz = 6 * t.Nu
        lim = t.limits if input_limits else None
        self.limits = InputConstraints(t.Nu, lim.tau_max if lim else None,
                                       lim.dtau_max if lim else None)
        self.qp = make_qp(t.qp, self.nz, t.N + self.limits.rows)
        # the packed model for the compiled kernels; the numpy reference has none
        self._packed = pack_model(model) if kernels == "compiled" else None
        self._qd = np.ascontiguousarray(np.diag(self.Q))
        self._rd = np.ascontiguousarray(np.diag(self.R))
