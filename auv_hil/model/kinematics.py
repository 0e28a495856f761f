"""Euler-angle kinematics (Fossen 2011, ch. 2): eta_dot = J(eta) nu, eq. (1) of the paper.

eta = [x y z phi theta psi] in NED (m, rad); nu = [u v w p q r] in body FRD (m/s, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.errors import NumericalError

DEFAULT_PITCH_MARGIN = 0.01
"""rad: J(eta) refuses |theta| closer than this to pi/2 (T(Theta) is singular there)."""


def Rzyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation body -> NED, zyx convention (Fossen 2011, eq. 2.18)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array([
        [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
        [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
        [-sth, cth * sphi, cth * cphi],
    ])


def Tzyx(phi: float, theta: float, margin: float = DEFAULT_PITCH_MARGIN) -> np.ndarray:
    """Angular-velocity transformation Theta_dot = T(Theta) [p q r] (Fossen 2011, eq. 2.29).

    Raises :class:`NumericalError` when |theta| is within ``margin`` (rad) of pi/2.
    """
    cth = math.cos(theta)
    if abs(cth) < math.sin(margin):
        raise NumericalError(f"pitch theta = {theta:.6f} rad is within {margin} rad of +-pi/2: "
                         "the Euler-angle kinematics J(eta) is singular there")
    sphi, cphi, tth = math.sin(phi), math.cos(phi), math.tan(theta)
    return np.array([
        [1.0, sphi * tth, cphi * tth],
        [0.0, cphi, -sphi],
        [0.0, sphi / cth, cphi / cth],
    ])


def J(eta: np.ndarray, margin: float = DEFAULT_PITCH_MARGIN) -> np.ndarray:
    """6-DOF kinematic transformation J(eta) = blkdiag(R(Theta), T(Theta)) (Fossen eq. 2.40)."""
    phi, theta, psi = float(eta[3]), float(eta[4]), float(eta[5])
    out = np.zeros((6, 6))
    out[:3, :3] = Rzyx(phi, theta, psi)
    out[3:, 3:] = Tzyx(phi, theta, margin)
    return out
