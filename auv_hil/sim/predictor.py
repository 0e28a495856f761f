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

import math

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.rk4 import euler_state, quat_state
from auv_hil.sim.integrator import QuatRK4

_NO_CURRENT = Current()


class Predictor:
    """Predicts (eta, nu) forward with the nominal model (no current) of one vehicle, with the
    sea surface at NED z ``surface_z`` (m; -inf: none) as the plant has it."""

    def __init__(self, model: Model, max_step: float = 0.01, kernels: str = "compiled",
                 surface_z: float = -math.inf) -> None:
        self.model, self.max_step = model, max_step
        self.rk4 = QuatRK4(model, _NO_CURRENT, kernels, surface_z)

    def __call__(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
                 delta: float) -> tuple[np.ndarray, np.ndarray]:
        """(eta, nu) after ``delta`` seconds (>= 0) under the wrench tau, integrated as the
        plant integrates (the same :class:`~auv_hil.sim.integrator.QuatRK4`, attitude as a unit
        quaternion); unchanged if the prediction fails (non-finite)."""
        if delta <= 0:
            return eta, nu
        n = max(1, int(np.ceil(delta / self.max_step)))
        s, done = self.rk4.steps(quat_state(np.concatenate((eta, nu))),
                                 np.asarray(tau, float), 0.0, delta / n, n)
        if done < n:
            return eta, nu
        x = euler_state(s)
        return x[:6].copy(), x[6:].copy()
