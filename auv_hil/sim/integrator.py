"""The one integrator of the project: classical RK4 of paper eqs. (1)-(2) on the plant state
s = [p; q; nu] (13: NED position m, unit quaternion body -> NED, body FRD velocity m/s, rad/s),
the wrench held over the step, q renormalised after each step (``auv_hil.model.rk4``), with the
free surface (``auv_hil.model.dynamics.submerged_fraction``) where the scene has one.

The native plant, the ardupilot-json plant and the bridge's delay predictor all step through
:class:`QuatRK4`; ``kernels`` picks the compiled numba kernel
(``auv_hil.model.compiled.rk4_quat_steps``) or the numpy reference
(``auv_hil.model.rk4.rk4_step_quat``), which the tests hold to each other to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.packing import check_kernels, pack_current, pack_model
from auv_hil.model.rk4 import rk4_step_quat


class QuatRK4:
    """n RK4 steps of one vehicle (``model``) under one current with the free surface at NED
    z ``surface_z`` (m; -inf, the default: no surface), on the chosen kernels."""

    def __init__(self, model: Model, current: Current, kernels: str = "compiled",
                 surface_z: float = -math.inf) -> None:
        self.model, self.current, self.kernels = model, current, check_kernels(kernels)
        self.surface_z = float(surface_z)
        if kernels == "compiled":
            from auv_hil.model.compiled import rk4_quat_steps  # numba: only on this path
            self._kernel = rk4_quat_steps
            self._p, self._c = pack_model(model), pack_current(current, self.surface_z)

    @property
    def broach_z(self) -> float:
        """NED z (m) of the CB above which the hull's top (h/2 above the CB) is out of the
        water (-inf without a surface)."""
        return self.surface_z + 0.5 * self.model.hull_height

    def steps(self, s: np.ndarray, tau: np.ndarray, t0: float, dt: float,
              n: int) -> tuple[np.ndarray, int]:
        """(the state after the steps completed, how many): n steps of length dt (s) from time
        t0 (s, the current's clock) under the held wrench tau = [X Y Z K M N] (N, N m). Fewer
        than n only when a step produced a non-finite state; the state returned is then the
        last finite one. ``s`` is not modified."""
        if self.kernels == "compiled":
            out = np.empty(13)
            done = self._kernel(self._p, self._c, s, tau, t0, dt, n, out)
            return out, done
        for i in range(n):
            nxt = rk4_step_quat(self.model, s, tau, self.current, t0 + i * dt, dt,
                                self.surface_z)
            if not np.all(np.isfinite(nxt)):
                return s, i
            s = nxt
        return np.array(s, float), n
