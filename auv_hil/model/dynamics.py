"""6-DOF AUV dynamics (Fossen 2011), pure functions of arrays.

Equation of motion used for simulation (paper eq. 2, with the rigid-body Coriolis term on the
vehicle's own velocity as Fossen 2011, sec. 10.3, writes it; only C_A and D see the current):

    M nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau,   nu_r = nu - nu_c

with D(nu_r) = D_L + D_n(nu_r) (Fossen 2011, eq. 7.12 / 6.59): the linear damping
D_L = -diag(Xu, Yv, Zw, Kp, Mq, Nr) of the vehicle file (zero where it has none, as for the
Naminow-D) plus the quadratic D_n(nu_r). The plant, the delay predictor and the controllers'
LPV model all evaluate this one D.

Frames: eta in NED (m, rad), nu, nu_c and tau in body FRD (m/s, rad/s; N, N m). Body origin at the
CB. The kinematics eta_dot = J(eta) nu use the vehicle's own velocity (paper eq. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv_hil.model.kinematics import DEFAULT_PITCH_MARGIN, J
from auv_hil.model.vehicle import Vehicle, skew

LINEAR_KEYS = ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")
"""Order of the linear damping derivatives in ``Model.lin`` (SNAME names)."""


@dataclass(frozen=True)
class Model:
    """Constant matrices and coefficients of one vehicle, computed once (SI units)."""

    vehicle: Vehicle
    M: np.ndarray
    Minv: np.ndarray
    M_RB: np.ndarray
    M_A: np.ndarray
    W: float
    B: float
    r_g: np.ndarray
    r_b: np.ndarray
    dmp: dict[str, float]
    pitch_margin: float = DEFAULT_PITCH_MARGIN
    lin: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """Linear damping derivatives [Xu Yv Zw Kp Mq Nr] (kg/s, kg m^2/s; <= 0), LINEAR_KEYS order."""
    hull_shape: str = "cylinder"
    hull_height: float = 0.0
    """The hull's vertical extent for the free surface (``submerged_fraction``; m)."""

    @classmethod
    def from_vehicle(cls, veh: Vehicle, pitch_margin: float = DEFAULT_PITCH_MARGIN) -> Model:
        M = veh.M
        lin = np.array([veh.linear_damping.get(k, 0.0) for k in LINEAR_KEYS])
        return cls(veh, M, np.linalg.inv(M), veh.M_RB, veh.M_A, veh.W, veh.B,
                   np.asarray(veh.r_g, float), np.asarray(veh.r_b, float), dict(veh.damping),
                   pitch_margin, lin, veh.hull_shape, veh.hull_height)


def submerged_fraction(model: Model, depth: float) -> float:
    """The part of the hull under water, in [0, 1], with its CB ``depth`` m below the surface
    (NED z of the CB minus the surface's; negative above it).

    The free surface, stated simply: the hull is level and its vertical extent is
    ``model.hull_height`` = h, centred on the CB; the submerged height is
    s = clip(depth + h/2, 0, h). A box submerges in proportion, s / h; a horizontal cylinder of
    diameter h by its circular segment, (a - sin a) / (2 pi) with a = 2 acos(1 - 2 s / h).
    The plant scales the buoyancy and the thrust (thrusters in air push nothing) by it, so a
    buoyant hull floats with its reserve buoyancy out of the water and no wrench lifts it out.
    1.0 exactly whenever the hull is fully under water (depth >= h/2)."""
    h = model.hull_height
    if depth >= 0.5 * h:
        return 1.0
    sub = min(max(depth + 0.5 * h, 0.0), h)
    if model.hull_shape == "box":
        return sub / h
    a = 2.0 * math.acos(1.0 - 2.0 * sub / h)
    return (a - math.sin(a)) / (2.0 * math.pi)


def m2c(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Coriolis-centripetal matrix from a symmetric inertia matrix (Fossen 2011, eq. 3.46 / 6.43).

    C(nu) = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]];
    it is skew-symmetric, so nu^T C(nu) nu = 0.
    """
    Ms = 0.5 * (M + M.T)
    nu1, nu2 = nu[:3], nu[3:]
    a = Ms[:3, :3] @ nu1 + Ms[:3, 3:] @ nu2
    b = Ms[3:, :3] @ nu1 + Ms[3:, 3:] @ nu2
    C = np.zeros((6, 6))
    Sa = skew(a)
    C[:3, 3:] = -Sa
    C[3:, :3] = -Sa
    C[3:, 3:] = -skew(b)
    return C


def coriolis_rb(model: Model, nu: np.ndarray) -> np.ndarray:
    """Rigid-body Coriolis matrix C_RB(nu) (Fossen 2011, eq. 3.46), 6x6."""
    return m2c(model.M_RB, nu)


def coriolis_a(model: Model, nu_r: np.ndarray) -> np.ndarray:
    """Added-mass Coriolis matrix C_A(nu_r) (Fossen 2011, eq. 6.43), 6x6."""
    return m2c(model.M_A, nu_r)


def damping(model: Model, nu_r: np.ndarray) -> np.ndarray:
    """Hydrodynamic damping D(nu_r) = D_L + D_n(nu_r), so that
    D(nu_r) nu_r = -[X_u u + X_uu |u| u, ...] (Fossen 2011, eq. 7.12).

    Linear terms X_u ... N_r on the diagonal (``model.lin``). Quadratic diagonal terms X_uu|u|,
    Y_vv|v|, Z_ww|w|, K_pp|p| (roll damping on |p|), M_qq|q|, N_rr|r|;
    cross terms Y_rr|r| (sway), Z_qq|q| (heave), M_ww|w| (pitch), N_vv|v| (yaw), as in the
    Uchihori (2021) / Prestero (2001) models. D is positive semi-definite in the energy sense.
    """
    d = model.dmp
    u, v, w, p, q, r = (abs(float(x)) for x in nu_r)
    D = np.diag(model.lin.astype(float))
    D[0, 0] += d["Xuu"] * u
    D[1, 1] += d["Yvv"] * v
    D[1, 5] = d["Yrr"] * r
    D[2, 2] += d["Zww"] * w
    D[2, 4] = d["Zqq"] * q
    D[3, 3] += d["Kpp"] * p
    D[4, 2] = d["Mww"] * w
    D[4, 4] += d["Mqq"] * q
    D[5, 1] = d["Nvv"] * v
    D[5, 5] += d["Nrr"] * r
    return -D


def restoring(model: Model, eta: np.ndarray) -> np.ndarray:
    """Restoring forces and moments g(eta) for a submerged body (Fossen 2011, eq. 4.6).

    Heave row is -(W - B) cos(theta) cos(phi). Units N and N m, body frame.
    """
    W, B = model.W, model.B
    xg, yg, zg = model.r_g
    xb, yb, zb = model.r_b
    phi, th = float(eta[3]), float(eta[4])
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi,
        (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi,
        -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth,
    ])


def nu_dot(model: Model, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
           nu_c: np.ndarray) -> np.ndarray:
    """Body acceleration from paper eq. 2: M^-1 (tau - C_RB(nu) nu - (C_A + D)(nu_r) nu_r - g)."""
    nu_r = nu - nu_c
    rhs = (tau - coriolis_rb(model, nu) @ nu
           - (coriolis_a(model, nu_r) + damping(model, nu_r)) @ nu_r
           - restoring(model, eta))
    return model.Minv @ rhs


def state_derivative(model: Model, x: np.ndarray, tau: np.ndarray,
                     nu_c: np.ndarray) -> np.ndarray:
    """Time derivative of the 12-state x = [eta; nu] (paper eqs. 1-2)."""
    eta, nu = x[:6], x[6:]
    return np.concatenate((J(eta, model.pitch_margin) @ nu, nu_dot(model, eta, nu, tau, nu_c)))
