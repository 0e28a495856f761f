"""Delay compensation for a networked controller (a state predictor, Smith-predictor style).

A wrench computed from the state stamped t reaches the vehicle at t + delta (state age at the
controller + the return trip + the plant's physics-step quantisation). Until then the vehicle
holds the previous wrench tau_{k-1}, which the controller knows. Predicting the measured state
forward by delta with the nominal model (paper eq. 2 without current, RK4) under tau_{k-1}, and
computing the wrench for that predicted state, removes the delay from the loop seen by the
controller. Without it MPC1 at the paper's tuning loses stability at about one physics step
(10 ms) of delay (docs/robustness.md, delay compensation).
"""

from __future__ import annotations

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.rk4 import euler_state, quat_state, rk4_step_quat

_NO_CURRENT = Current()


class Predictor:
    """Predicts (eta, nu) forward with the nominal model (no current) of one vehicle."""

    def __init__(self, model: Model, max_step: float = 0.01, compiled: bool = True) -> None:
        self.model, self.max_step, self.compiled = model, max_step, compiled
        if compiled:
            from auv_hil.model.packing import pack_current, pack_model
            self._p, self._c = pack_model(model), pack_current(_NO_CURRENT)
            self._out = np.empty(13)

    def __call__(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
                 delta: float) -> tuple[np.ndarray, np.ndarray]:
        """(eta, nu) after ``delta`` seconds (>= 0) under the wrench tau, integrated as the
        plant integrates (attitude as a unit quaternion); unchanged if the prediction fails
        (non-finite)."""
        if delta <= 0:
            return eta, nu
        n = max(1, int(np.ceil(delta / self.max_step)))
        h = delta / n
        s = quat_state(np.concatenate((eta, nu)))
        if self.compiled:
            from auv_hil.model.compiled import rk4_quat_steps
            if rk4_quat_steps(self._p, self._c, s, np.asarray(tau, float), 0.0, h, n,
                              self._out) < n:
                return eta, nu
            s = self._out
        else:
            for i in range(n):
                s = rk4_step_quat(self.model, s, tau, _NO_CURRENT, i * h, h)
            if not np.all(np.isfinite(s)):
                return eta, nu
        x = euler_state(s)
        return x[:6].copy(), x[6:].copy()
