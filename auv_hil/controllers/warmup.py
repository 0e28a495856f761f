"""Load (or compile) every compiled path of a controller before it is timed or served.

The first step from a reset takes another path than the steady state (no previous measurement,
a cold Riccati warm start), so one step is not enough: on a cold numba cache the steady-state
kernels would otherwise compile for seconds in the middle of a run. Three steps from slightly
different states, then a reset, leave the controller as new.
"""

from __future__ import annotations

import numpy as np

from auv_hil.controllers.base import Controller

_OFFSET = np.array([0.1, -0.1, 0.05, 0.01, -0.01, 0.05])   # m, m, m, rad, rad, rad


def warm_up(ctrl: Controller, eta0: np.ndarray, nu0: np.ndarray, eta_ref: np.ndarray) -> None:
    """Three throw-away steps of the controller's own period ``ctrl.Ts`` (s) around
    (eta0, nu0) towards eta_ref, then reset."""
    for k in range(3):
        ctrl.step(k * ctrl.Ts, np.asarray(eta0, float) + _OFFSET * k, nu0, eta_ref)
    ctrl.reset()
