"""The packed model: one flat float64 vector of a vehicle's parameters, with named slices, read by
every compiled kernel (``auv_hil.model.compiled``, ``auv_hil.controllers.compiled``).

Kept apart from the kernels so that packing, and everything that only needs the layout, does
not load numba (a service on the numpy kernels never does).
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model

# Packed model layout: p = pack_model(model), float64, SIZE entries; 6x6 blocks row-major.
MINV = slice(0, 36)        # M^-1 = (M_RB + M_A)^-1
M_RB = slice(36, 72)       # rigid-body inertia about the body origin (kg, kg m, kg m^2)
M_A = slice(72, 108)       # added mass, M_A = -[derivatives] (Fossen's sign convention)
W = 108                    # weight (N)
B = 109                    # buoyancy (N)
R_G = slice(110, 113)      # centre of gravity in body FRD (m)
R_B = slice(113, 116)      # centre of buoyancy in body FRD (m)
DAMP = slice(116, 126)     # quadratic damping derivatives, in DAMPING_KEYS order
SIN_MARGIN = 126           # sin(pitch margin): |cos theta| below it is refused
LIN = slice(127, 133)      # linear damping derivatives Xu Yv Zw Kp Mq Nr (dynamics.LINEAR_KEYS)
HULL_BOX = 133             # 1.0: the hull is a box, 0.0: a horizontal cylinder
HULL_H = 134               # the hull's height (m), for the free surface
SIZE = 135

DAMPING_KEYS = ("Xuu", "Yvv", "Zww", "Kpp", "Mqq", "Nrr", "Yrr", "Zqq", "Mww", "Nvv")
"""Order of the damping coefficients in ``p[DAMP]`` (SNAME names; N s^2/m^2, N m s^2, ...)."""

_KIND = {"none": 0, "constant": 1, "paper": 2}

KERNELS = ("compiled", "numpy")
"""The kernel switch, one name everywhere (configs, controllers, plant, predictor):
"compiled", the numba kernels; "numpy", the readable reference they are tested against."""


def check_kernels(kernels: str) -> str:
    """``kernels`` if it is one of :data:`KERNELS`, else ValueError naming the choices."""
    if kernels not in KERNELS:
        raise ValueError(f"kernels must be one of {', '.join(KERNELS)}, got {kernels!r}")
    return kernels


def pack_model(model: Model) -> np.ndarray:
    """The flat float64 parameter vector of a model, laid out as the slices above."""
    p = np.empty(SIZE)
    p[MINV] = model.Minv.ravel()
    p[M_RB] = model.M_RB.ravel()
    p[M_A] = model.M_A.ravel()
    p[W], p[B] = model.W, model.B
    p[R_G] = model.r_g
    p[R_B] = model.r_b
    p[DAMP] = [model.dmp[k] for k in DAMPING_KEYS]
    p[SIN_MARGIN] = math.sin(model.pitch_margin)
    p[LIN] = model.lin
    p[HULL_BOX] = 1.0 if model.hull_shape == "box" else 0.0
    p[HULL_H] = model.hull_height
    return p


SURFACE_Z = 8
"""Index, in ``pack_current``'s vector, of the NED z (m) of the sea surface in the integrator's
frame (-inf: no surface, the hull is always under water)."""


def pack_current(cur: Current, surface_z: float = -math.inf) -> np.ndarray:
    """Flat parameter vector of the water: the current model (kind, V_c, beta_c, d_c, offset
    flag, nu_c) and, at ``SURFACE_Z``, where the free surface is (NED z, m)."""
    return np.array([_KIND[cur.kind], cur.V_c, cur.beta_c, cur.d_c,
                     1.0 if cur.offset_on_heave else 0.0, *cur.velocity, surface_z])
