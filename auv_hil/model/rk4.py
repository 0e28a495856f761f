"""RK4 integration of paper eqs. (1)-(2) with the wrench held constant over the step: the numpy
reference that the compiled kernel (``auv_hil.model.compiled.rk4_steps``) is tested against.

State x = [eta; nu] (NED m, rad; body FRD m/s, rad/s); tau = [X Y Z K M N] (N, N m).
"""

from __future__ import annotations

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model, state_derivative


def rk4_step(model: Model, x: np.ndarray, tau: np.ndarray, current: Current, t: float,
             dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of length dt (s) from time t, tau held constant."""
    c0, ch, c1 = current.nu_c(t), current.nu_c(t + 0.5 * dt), current.nu_c(t + dt)
    k1 = state_derivative(model, x, tau, c0)
    k2 = state_derivative(model, x + 0.5 * dt * k1, tau, ch)
    k3 = state_derivative(model, x + 0.5 * dt * k2, tau, ch)
    k4 = state_derivative(model, x + dt * k3, tau, c1)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
