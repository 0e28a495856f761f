"""Delay compensation for a networked controller (a state predictor, Smith-predictor style).

A wrench computed from the state stamped t reaches the vehicle at t + delta (state age at the
controller + the return trip + the plant's physics-step quantisation). Until then the vehicle
holds the previous wrench tau_{k-1}, which the controller knows. Predicting the measured state
forward by delta with the nominal model (paper eq. 2 without current, RK4) under tau_{k-1}, and
computing the wrench for that predicted state, removes the delay from the loop seen by the
controller. Without it MPC1 at the paper's tuning loses stability at about one physics step
(10 ms) of delay (README 'Timing').
"""

from __future__ import annotations

import numpy as np

from .current import Current
from .dynamics import Model
from .plant import rk4_step

_NO_CURRENT = Current()


def predict_state(model: Model, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
                  delta: float, max_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """(eta, nu) after ``delta`` seconds (>= 0) of the nominal model under the wrench tau."""
    if delta <= 0:
        return eta, nu
    n = max(1, int(np.ceil(delta / max_step)))
    h = delta / n
    x = np.concatenate((eta, nu))
    for i in range(n):
        x = rk4_step(model, x, tau, _NO_CURRENT, i * h, h)
    return x[:6], x[6:]
