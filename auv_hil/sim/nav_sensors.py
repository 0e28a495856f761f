"""The navigation sensors of an underwater vehicle: a DVL and a dock-relative position fix
(figures from the scenario's ``[navigation]``, ``auv_hil.model.navigation``).

Each is a small object with its own seeded random stream (one stream per sensor, from the
scenario's seed, so adding a sensor does not change another's noise) that says when it is due
and what it reads, from the plant's true state:

* :class:`DvlSensor`: velocity over ground in the body frame FRD (m/s), white noise per axis,
  and the body displacement since its last reading (m: velocity x interval, as the companion
  computer's DVL drivers integrate it), no reading above the instrument's maximum speed;
* :class:`FixSensor`: the NED position (m) relative to a local origin and the attitude (zyx
  Euler rad: a marker's pose gives all three), white noise per axis.

Times are the firmware's (s); the true state x = [eta; nu] is the plant's (NED m, zyx Euler
rad; body FRD m/s, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.kinematics import wrap
from auv_hil.model.navigation import DockFix, Dvl

DVL_STREAM, FIX_STREAM = 101, 102     # seed offsets of the two random streams


class _Periodic:
    """Due every 1 / rate_hz s of firmware time, from the first call on."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.next_t: float | None = None

    def due(self, t: float) -> bool:
        if self.next_t is None or t < self.next_t - 10 * self.period:   # first, or restart
            self.next_t = t
        if t + 1e-9 < self.next_t:
            return False
        self.next_t += self.period * max(1, math.floor((t - self.next_t) / self.period) + 1)
        return True


class DvlSensor:
    """A bottom-locked DVL (module docstring)."""

    def __init__(self, dvl: Dvl, seed: int) -> None:
        self.sigma, self.max_speed = dvl.sigma.value, dvl.max_speed.value
        self.clock = _Periodic(dvl.rate_hz.value)
        self.rng = np.random.default_rng([seed, DVL_STREAM])
        self.last_t: float | None = None
        self.last_euler: np.ndarray | None = None

    def due(self, t: float) -> bool:
        """Whether a reading is due at firmware time t (s) (then :meth:`read` it)."""
        return self.clock.due(t)

    def read(self, t: float, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray,
                                                      np.ndarray] | None:
        """The reading at firmware time t (s) of the true state x: (interval s since the last
        reading, measured body velocity m/s, body displacement m, change of the zyx Euler
        angles rad over the interval), or None above the maximum speed (no bottom lock). The
        first reading has interval 0 and no displacement."""
        v = np.asarray(x[6:9], float) + self.rng.normal(0.0, self.sigma, 3)
        euler = np.asarray(x[3:6], float)
        dt = 0.0 if self.last_t is None or t < self.last_t else t - self.last_t
        d_euler = (np.zeros(3) if self.last_euler is None
                   else wrap(euler - self.last_euler))
        self.last_t, self.last_euler = t, euler.copy()
        if np.linalg.norm(x[6:9]) > self.max_speed:
            return None                 # no bottom lock that fast: the driver sends nothing
        return dt, v, v * dt, d_euler


class FixSensor:
    """A dock-relative position fix (module docstring); positions relative to ``origin``
    (NED m, the frame the autopilot's local position is in)."""

    def __init__(self, fix: DockFix, seed: int, origin) -> None:
        self.sigma, self.sigma_yaw = fix.sigma.value, fix.sigma_yaw.value
        self.clock = _Periodic(fix.rate_hz.value)
        self.rng = np.random.default_rng([seed, FIX_STREAM])
        self.origin = np.asarray(origin, float)

    def due(self, t: float) -> bool:
        """Whether a fix is due at firmware time t (s) (then :meth:`read` it)."""
        return self.clock.due(t)

    def read(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fix of the true state x: (NED position m relative to the origin, zyx Euler
        angles rad wrapped to (-pi, pi], each with its noise)."""
        pos = np.asarray(x[:3], float) - self.origin + self.rng.normal(0.0, self.sigma, 3)
        euler = np.asarray(x[3:6], float) + self.rng.normal(0.0, self.sigma_yaw, 3)
        return pos, wrap(euler)
