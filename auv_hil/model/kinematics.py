"""Euler-angle kinematics (Fossen 2011, ch. 2): eta_dot = J(eta) nu, eq. (1) of the paper.

eta = [x y z phi theta psi] in NED (m, rad); nu = [u v w p q r] in body FRD (m/s, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.errors import NumericalError

DEFAULT_PITCH_MARGIN = 0.01
"""rad: J(eta) refuses |theta| closer than this to pi/2 (T(Theta) is singular there)."""


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to (-pi, pi]."""
    w = np.mod(np.asarray(a, float) + math.pi, 2.0 * math.pi) - math.pi
    return np.where(w == -math.pi, math.pi, w)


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


# -- unit quaternion (Fossen 2011, sec. 2.2.2): q = [eta, eps1, eps2, eps3], scalar first, the
# -- same order as MAVLink's [w, x, y, z]; body -> NED. The plant integrates attitude this way.

def Rquat(q: np.ndarray) -> np.ndarray:
    """Rotation body -> NED of a unit quaternion (Fossen 2011, eq. 2.72):
    R(q) = I + 2 eta S(eps) + 2 S(eps)^2, written out entry by entry."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


def Tquat(q: np.ndarray) -> np.ndarray:
    """q_dot = T(q) [p q r] (Fossen 2011, eq. 2.78), 4x3; defined for every attitude."""
    w, x, y, z = (float(v) for v in q)
    return 0.5 * np.array([
        [-x, -y, -z],
        [w, -z, y],
        [z, w, -x],
        [-y, x, w],
    ])


def euler2q(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion of the zyx Euler angles (rad): q = q_z(psi) q_y(theta) q_x(phi), the
    closed form of Fossen 2011, eq. 2.83; eta >= 0 is not enforced (q and -q are one attitude)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def q2euler(q: np.ndarray) -> np.ndarray:
    """zyx Euler angles [phi, theta, psi] of a unit quaternion (Fossen 2011, eq. 2.77, from the
    entries of R(q)): phi, psi in (-pi, pi], theta in [-pi/2, pi/2] -- what an INS reports.
    At theta = +-pi/2 the split between phi and psi is not unique (gimbal lock): there phi = 0
    and psi carries the whole rotation about the vertical, so R(euler) = R(q) still holds."""
    w, x, y, z = (float(v) for v in q)
    r31 = 2.0 * (x * z - y * w)
    r32, r33 = 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)
    theta = -math.asin(max(-1.0, min(1.0, r31)))
    if math.hypot(r32, r33) < _LOCK:   # |cos theta|: r32, r33, r21, r11 all vanish
        phi = 0.0
        psi = math.atan2(-2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z))   # -r12, r22
    else:
        phi = math.atan2(r32, r33)
        psi = math.atan2(2.0 * (x * y + z * w), 1.0 - 2.0 * (y * y + z * z))
    return np.array([_half_open(phi), theta, _half_open(psi)])


# |cos theta| below which q2euler takes the gimbal-lock branch: about sqrt(machine epsilon),
# where the general branch's atan2 loses half its digits and the lock branch's error (of order
# |cos theta| in R) is as small
_LOCK = 1e-8


def _half_open(a: float) -> float:
    """atan2's -pi (from a -0.0) as +pi, so the range is (-pi, pi]."""
    return math.pi if a == -math.pi else a
