"""What ArduPilot's JSON interface wants of one physics frame: the sensors, compiled (numba).

The frame itself is the project's one RK4 on the unit-quaternion plant
(``auv_hil.sim.integrator.QuatRK4``: paper eqs. 1-2 with the vehicle's linear damping, Fossen
2011 eq. 7.12). This module maps a step s0 -> s1 of the plant state s = [p; q; nu] (NED m, unit
quaternion body -> NED, body FRD m/s and rad/s) to ArduPilot's sensors, at the end of the step:

* the gyro [p, q, r] (rad/s, body FRD);
* the specific force ``a - R^T g_w`` (m/s^2, body FRD), with ``a = (v1 - v0) / dt + omega x v``
  the acceleration of the body origin (the CB) and ``g_w = [0, 0, GRAVITY]`` the firmware's
  gravity, so a still vehicle reads z = -GRAVITY whatever the vehicle's own g;
* the NED velocity ``R(q) v`` (m/s);
* the attitude quaternion [w, x, y, z] body -> NED, with w >= 0;
* the body acceleration dv/dt (m/s^2), for the tap and the tests.

The frame mapping (the firmware's NED is the scenario's moved down by the home depth) is the
service's (``plant_sim.json_physics``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from auv_hil.model.compiled import rotation_quat

GRAVITY = 9.80665     # m/s^2, ArduPilot's GRAVITY_MSS: the world the firmware's IMU lives in
SENSORS = 16          # gyro 3, accel 3, v_ned 3, quaternion 4, nu_dot[:3] 3


@njit(cache=True)
def sensors(s0, s1, dt, sens):
    """The sensors (module docstring) of the step s0 -> s1 of length dt (s) into ``sens``."""
    R = np.empty((3, 3))
    rotation_quat(s1[3:7], R)
    u, v, w, p, q, r = s1[7], s1[8], s1[9], s1[10], s1[11], s1[12]
    du = (s1[7] - s0[7]) / dt
    dv = (s1[8] - s0[8]) / dt
    dw = (s1[9] - s0[9]) / dt
    sens[0], sens[1], sens[2] = p, q, r
    # specific force: a - R^T [0, 0, g]; R^T's last column is R's last row
    sens[3] = du + q * w - r * v - R[2, 0] * GRAVITY
    sens[4] = dv + r * u - p * w - R[2, 1] * GRAVITY
    sens[5] = dw + p * v - q * u - R[2, 2] * GRAVITY
    for i in range(3):
        sens[6 + i] = R[i, 0] * u + R[i, 1] * v + R[i, 2] * w
    sign = -1.0 if s1[3] < 0.0 else 1.0
    for i in range(4):
        sens[9 + i] = sign * s1[3 + i]
    sens[13], sens[14], sens[15] = du, dv, dw


def still_sensors(s: np.ndarray) -> np.ndarray:
    """The sensors of a vehicle held still at the pose of the plant state s (the mooring)."""
    s = np.array(s, float)
    s[7:] = 0.0
    sens = np.empty(SENSORS)
    sensors(s, s, 1.0, sens)
    return sens
