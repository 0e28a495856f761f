"""One physics frame of the ardupilot-json plant: RK4 of paper eqs. (1)-(2) plus the vehicle's
linear damping, and the sensors ArduPilot's JSON interface wants, compiled (numba) with a numpy
reference the tests hold it to.

Equation of motion (Fossen 2011, eq. 7.12 with D(nu_r) = D_L + D_n(nu_r)):

    M nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r + (D_L + D_n(nu_r)) nu_r + g(eta) = tau

``D_n`` and the rest are the shared model's (``auv_hil.model.compiled``, evaluated by its kernels);
``D_L = -diag(Xu, Yv, Zw, Kp, Mq, Nr)`` enters every RK4 stage as the force ``-D_L nu_r``.
The controllers' model has no linear term (yet): for a vehicle with one it is model mismatch.

Sensors at the end of the step (body FRD, NED): the gyro [p, q, r]; the specific force
``a - R^T g_w`` with ``a = (v_{k+1} - v_k) / dt + omega x v`` the acceleration of the body origin
(the CB) and ``g_w = [0, 0, GRAVITY]`` the firmware's gravity (so a still vehicle reads
z = -GRAVITY whatever the vehicle's own g); the NED velocity ``R(Theta) v``; the attitude quaternion
[w, x, y, z] of the zyx Euler angles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv_hil.model.compiled import current_velocity, euler_deriv, rotation_zyx
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model, state_derivative
from auv_hil.model.kinematics import Rzyx
from auv_hil.model.vehicle import Vehicle

GRAVITY = 9.80665     # m/s^2, ArduPilot's GRAVITY_MSS: the world the firmware's IMU lives in
LINEAR_KEYS = ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")
SENSORS = 16          # gyro 3, accel 3, v_ned 3, quaternion 4, nu_dot[:3] 3


def linear_damping(veh: Vehicle) -> np.ndarray:
    """The 6 linear damping derivatives (Xu ... Nr; 0 where the file has none)."""
    return np.array([veh.linear_damping.get(k, 0.0) for k in LINEAR_KEYS])


@njit(cache=True)
def _stage(p, lin, x, tau, nuc, k, tmp_tau):
    for i in range(6):
        tmp_tau[i] = tau[i] + lin[i] * (x[6 + i] - nuc[i])
    return euler_deriv(p, x, tmp_tau, nuc, k)


@njit(cache=True)
def frame_step(p, c, lin, x, tau, t, dt, out, sens):
    """One RK4 step of length dt (s) from (t, x) under tau with linear damping ``lin``; the new
    state into ``out``, the sensors into ``sens`` (see the module docstring). False, with
    ``out`` = x, if the step hit the pitch singularity or a non-finite value."""
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    tmp = np.empty(12)
    tt = np.empty(6)
    c0 = np.empty(6)
    ch = np.empty(6)
    c1 = np.empty(6)
    out[:] = x
    current_velocity(c, t, c0)
    current_velocity(c, t + 0.5 * dt, ch)
    current_velocity(c, t + dt, c1)
    if not _stage(p, lin, x, tau, c0, k1, tt):
        return False
    tmp[:] = x + 0.5 * dt * k1
    if not _stage(p, lin, tmp, tau, ch, k2, tt):
        return False
    tmp[:] = x + 0.5 * dt * k2
    if not _stage(p, lin, tmp, tau, ch, k3, tt):
        return False
    tmp[:] = x + dt * k3
    if not _stage(p, lin, tmp, tau, c1, k4, tt):
        return False
    tmp[:] = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    for i in range(12):
        if not math.isfinite(tmp[i]):
            return False
    out[:] = tmp
    _sensors(x, out, dt, sens)
    return True


@njit(cache=True)
def _sensors(x0, x, dt, sens):
    phi, th, psi = x[3], x[4], x[5]
    R = np.empty((3, 3))
    rotation_zyx(phi, th, psi, R)
    u, v, w, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    a0 = (x[6] - x0[6]) / dt + q * w - r * v
    a1 = (x[7] - x0[7]) / dt + r * u - p * w
    a2 = (x[8] - x0[8]) / dt + p * v - q * u
    sens[0], sens[1], sens[2] = p, q, r
    # specific force: a - R^T [0, 0, g]; R^T's last column is R's last row
    sens[3] = a0 - R[2, 0] * GRAVITY
    sens[4] = a1 - R[2, 1] * GRAVITY
    sens[5] = a2 - R[2, 2] * GRAVITY
    for i in range(3):
        sens[6 + i] = R[i, 0] * u + R[i, 1] * v + R[i, 2] * w
    h1, h2, h3 = 0.5 * phi, 0.5 * th, 0.5 * psi
    c1, s1, c2, s2, c3, s3 = (math.cos(h1), math.sin(h1), math.cos(h2), math.sin(h2),
                              math.cos(h3), math.sin(h3))
    sens[9] = c1 * c2 * c3 + s1 * s2 * s3
    sens[10] = s1 * c2 * c3 - c1 * s2 * s3
    sens[11] = c1 * s2 * c3 + s1 * c2 * s3
    sens[12] = c1 * c2 * s3 - s1 * s2 * c3
    sens[13] = (x[6] - x0[6]) / dt
    sens[14] = (x[7] - x0[7]) / dt
    sens[15] = (x[8] - x0[8]) / dt


def still_sensors(x: np.ndarray) -> np.ndarray:
    """The sensors of a vehicle held still at pose x[:6] (the mooring before release)."""
    x = np.array(x, float)
    x[6:] = 0.0
    sens = np.empty(SENSORS)
    _sensors(x, x, 1.0, sens)
    return sens


# -- numpy reference ---------------------------------------------------------------------------
def reference_step(model: Model, lin: np.ndarray, x: np.ndarray, tau: np.ndarray,
                   current: Current, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`frame_step` in numpy (``auv_hil.model.dynamics``): the new state and the gyro,
    specific force and NED velocity (9 values)."""
    def f(xs, tc):
        nuc = current.nu_c(tc)
        return state_derivative(model, xs, tau + lin * (xs[6:] - nuc), nuc)
    k1 = f(x, t)
    k2 = f(x + 0.5 * dt * k1, t + 0.5 * dt)
    k3 = f(x + 0.5 * dt * k2, t + 0.5 * dt)
    k4 = f(x + dt * k3, t + dt)
    xn = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    R = Rzyx(*xn[3:6])
    v, om = xn[6:9], xn[9:12]
    a = (xn[6:9] - x[6:9]) / dt + np.cross(om, v)
    return xn, np.concatenate((om, a - R.T @ [0.0, 0.0, GRAVITY], R @ v))
