"""Delay compensation for a networked controller (a state predictor, Smith-predictor style).

A wrench computed from the state stamped t reaches the vehicle at t + delta (state age at the
controller + the return trip + the plant's physics-step quantisation). Until then the vehicle
holds the previous wrench tau_{k-1}, which the controller knows. Predicting the measured state
forward by delta with the nominal model (paper eq. 2 without current, RK4) under tau_{k-1}, and
computing the wrench for that predicted state, removes the delay from the loop seen by the
controller. Without it MPC1 at the paper's tuning loses stability at about one physics step
(10 ms) of delay (docs/robustness.md, delay compensation).

The nominal model has no current, which the vehicle cannot measure: moving through the water,
it sees the drag of the ground speed instead of the water speed and predicts an acceleration
that is not there (on the Naminow-D sliding 0.27 m/s in sway across a 0.05 m/s current, about
15 N; on the live stream the vehicle then held 0.1 mm off the dock in y, whichever way the dock
went). :meth:`Predictor.learn` measures that error of the model, body FRD m/s^2 and rad/s^2:
the measured velocity against the model's from the previous measured state over the interval,
under the wrench the vehicle held, averaged over about ``1 / LEARN_WEIGHT`` states; the
prediction carries it as a constant acceleration a, nu + a delta and eta + J(eta) a delta^2 / 2
(paper eq. 1), on top of the model's.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.kinematics import J
from auv_hil.model.rk4 import euler_state, quat_state
from auv_hil.sim.integrator import QuatRK4

_NO_CURRENT = Current()
LEARN_WEIGHT = 0.1      # the weight of each new state in the model error's average
LEARN_GAP_S = 0.5       # s: states further apart (or going back) are not one interval


class Predictor:
    """Predicts (eta, nu) forward with the nominal model (no current) of one vehicle, with the
    sea surface at NED z ``surface_z`` (m; -inf: none) as the plant has it."""

    def __init__(self, model: Model, max_step: float = 0.01, kernels: str = "compiled",
                 surface_z: float = -math.inf) -> None:
        self.model, self.max_step = model, max_step
        self.rk4 = QuatRK4(model, _NO_CURRENT, kernels, surface_z)
        self.forget()

    def forget(self) -> None:
        """No model error known: the next measured state starts the estimate again."""
        self.model_error = np.zeros(6)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None

    def learn(self, t: float, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray) -> None:
        """The measured state (eta, nu) stamped t (s), and the wrench tau (N, N m) the vehicle
        held since the last measured state: the model's acceleration error over the interval
        (module docstring) into ``model_error``. A first state, one more than ``LEARN_GAP_S``
        after the last or before it, or a non-finite error only starts a new interval."""
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        last, self._last = self._last, (float(t), eta.copy(), nu.copy())
        if last is None or not 0.0 < t - last[0] <= LEARN_GAP_S:
            return
        dt = t - last[0]
        got = self._model(last[1], last[2], tau, dt)
        if got is None:
            return
        a = (nu - got[1]) / dt
        if np.all(np.isfinite(a)):
            self.model_error += LEARN_WEIGHT * (a - self.model_error)

    def _model(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
               delta: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(eta, nu) after delta (s) by the nominal model alone; None if it fails."""
        n = max(1, int(np.ceil(delta / self.max_step)))
        s, done = self.rk4.steps(quat_state(np.concatenate((eta, nu))),
                                 np.asarray(tau, float), 0.0, delta / n, n)
        if done < n:
            return None
        x = euler_state(s)
        return x[:6].copy(), x[6:].copy()

    def __call__(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
                 delta: float) -> tuple[np.ndarray, np.ndarray]:
        """(eta, nu) after ``delta`` seconds (>= 0) under the wrench tau, integrated as the
        plant integrates (the same :class:`~auv_hil.sim.integrator.QuatRK4`, attitude as a unit
        quaternion), with the model's learnt error carried along; unchanged if the prediction
        fails (non-finite)."""
        if delta <= 0:
            return eta, nu
        got = self._model(eta, nu, tau, delta)
        if got is None:
            return eta, nu
        e, n = got
        a = self.model_error
        return (e + J(e, self.model.pitch_margin) @ (0.5 * delta * delta * a),
                n + a * delta)
