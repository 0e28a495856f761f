"""Euler angles (zyx, Fossen 2011 eq. 2.18) <-> unit quaternion [w x y z] (MAVLink order)."""

from __future__ import annotations

import math

import numpy as np


def euler_to_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of the zyx Euler angles (rad), body -> NED."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def quat_to_euler(q) -> np.ndarray:
    """zyx Euler angles [phi, theta, psi] (rad) of a quaternion [w, x, y, z]; psi in (-pi, pi]."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"not a valid quaternion: {list(q)!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([phi, theta, psi])
