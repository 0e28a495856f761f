"""RK4 integration of paper eqs. (1)-(2) with the wrench held constant over the step: the numpy
reference that the compiled kernel (``auv_hil.model.compiled.rk4_quat_steps``) is tested
against; ``auv_hil.sim.integrator.QuatRK4`` runs one or the other.

The plant's form (the paper's Euler-angle state is an output only, :func:`euler_state`):

* :func:`rk4_step_quat`, the plant's state s = [p; q; nu] (13): NED position (m), the unit
  quaternion q = [eta, eps1, eps2, eps3] body -> NED (Fossen 2011, sec. 2.2.2), body velocity.
  p_dot = R(q) nu_1 (eq. 2.72), q_dot = T(q) nu_2 (eq. 2.78), and the kinetics of eq. 2 with
  g from R(q). One classical RK4 step on all 13 states, then q is renormalised: the projection
  back onto |q| = 1 changes the step by the O(dt^5) drift RK4 leaves in |q|, so the order of the
  method is kept (Fossen 2011, sec. 2.2.2 discusses the alternative of a normalising term
  gamma/2 (1 - q^T q) q in q_dot, which only damps the drift). Defined for every attitude.

tau = [X Y Z K M N] (N, N m) in body FRD.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model, coriolis_a, coriolis_rb, damping, submerged_fraction
from auv_hil.model.kinematics import Rquat, Tquat, euler2q, q2euler

P, Q, NU = slice(0, 3), slice(3, 7), slice(7, 13)
"""The parts of the plant's 13-state s = [p; q; nu]."""


def quat_state(x: np.ndarray) -> np.ndarray:
    """The plant's s = [p; q; nu] of an Euler-angle state x = [eta; nu]."""
    x = np.asarray(x, float)
    return np.concatenate((x[:3], euler2q(*x[3:6]), x[6:]))


def euler_state(s: np.ndarray) -> np.ndarray:
    """The Euler-angle outputs x = [eta; nu] of a plant state s (angles as :func:`q2euler`)."""
    return np.concatenate((s[P], q2euler(s[Q]), s[NU]))


def restoring_quat(model: Model, q: np.ndarray, frac: float = 1.0) -> np.ndarray:
    """g of Fossen 2011, eq. 4.5, from the attitude as a rotation, with the buoyancy scaled by
    the submerged fraction ``frac`` (``dynamics.submerged_fraction``): with k = R(q)^T e_z (the
    NED down axis in body FRD), g = -[(W - f B) k; (W r_g - f B r_b) x k] (N, N m). Equals
    ``dynamics.restoring(eta)`` (eq. 4.6) for a submerged hull wherever the Euler angles exist."""
    k = Rquat(q)[2]
    B = frac * model.B
    a = model.W * model.r_g - B * model.r_b
    return -np.concatenate(((model.W - B) * k, np.cross(a, k)))


def state_derivative_quat(model: Model, s: np.ndarray, tau: np.ndarray, nu_c: np.ndarray,
                          surface_z: float = -math.inf) -> np.ndarray:
    """ds/dt of s = [p; q; nu]: [R(q) nu_1; T(q) nu_2; M^-1 (f tau - C_RB(nu) nu
    - (C_A + D)(nu_r) nu_r - g(q, f))], nu_r = nu - nu_c (paper eqs. 1-2, quaternion
    kinematics), f the submerged fraction of the hull with the free surface at NED z
    ``surface_z`` (m): buoyancy and thrust scale with it."""
    q, nu = s[Q], s[NU]
    nu_r = nu - nu_c
    frac = submerged_fraction(model, float(s[2]) - surface_z)
    rhs = (frac * tau - coriolis_rb(model, nu) @ nu
           - (coriolis_a(model, nu_r) + damping(model, nu_r)) @ nu_r
           - restoring_quat(model, q, frac))
    return np.concatenate((Rquat(q) @ nu[:3], Tquat(q) @ nu[3:], model.Minv @ rhs))


def rk4_step_quat(model: Model, s: np.ndarray, tau: np.ndarray, current: Current, t: float,
                  dt: float, surface_z: float = -math.inf) -> np.ndarray:
    """One RK4 step of length dt (s) of the plant state s from time t, tau held, q renormalised,
    the free surface at NED z ``surface_z`` (m; -inf: none) (a non-finite result is returned
    as it is: the caller refuses it)."""
    c0, ch, c1 = current.nu_c(t), current.nu_c(t + 0.5 * dt), current.nu_c(t + dt)
    k1 = state_derivative_quat(model, s, tau, c0, surface_z)
    k2 = state_derivative_quat(model, s + 0.5 * dt * k1, tau, ch, surface_z)
    k3 = state_derivative_quat(model, s + 0.5 * dt * k2, tau, ch, surface_z)
    k4 = state_derivative_quat(model, s + dt * k3, tau, c1, surface_z)
    out = s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[Q] /= np.linalg.norm(out[Q])
    return out
