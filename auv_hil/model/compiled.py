"""Compiled (numba) model: the packed parameter layout, one kernel per model term, and RK4
integration of paper eqs. (1)-(2) with the attitude as a unit quaternion (``auv_hil.model.rk4``).

The numpy code in ``kinematics``, ``dynamics`` and ``rk4`` is the readable reference; the tests
compare these kernels against it to 1e-12. Every compiled user of the model (the plant's and the
delay predictor's :func:`rk4_quat_steps`, the controllers' kernels in
``auv_hil.controllers.compiled``) reads one flat float64 vector made by :func:`pack_model`,
through the named slices below, and evaluates the model through the same kernels:

* :func:`coriolis_add`: C(nu) from a symmetric inertia (Fossen 2011, eq. 3.46 / 6.43);
* :func:`damping_add`: the quadratic damping D(nu) of ``dynamics.damping``;
* :func:`kinematics`: J(eta) = blkdiag(R(Theta), T(Theta)) (Fossen 2011, eqs. 2.18, 2.29, 2.40);
* :func:`restoring`: g(eta) for a submerged body (Fossen 2011, eq. 4.6);
* :func:`restoring_quat`: the same g from the rotation R(q) (eq. 4.5), for the plant.

:func:`rk4_quat_steps` integrates [p; q; nu] with a unit quaternion and is defined for every
attitude: it is the one RK4 of the native plant, the ardupilot-json plant and the delay
predictor (through ``auv_hil.sim.integrator.QuatRK4``). The Euler-angle J(eta), singular at
theta = +-pi/2, is the controllers' model only.

Frames and units as in ``dynamics``: eta in NED (m, rad); nu, nu_c and tau in body FRD
(m/s, rad/s; N, N m); body origin at the CB.

numba's on-disk cache (``cache=True``) checks only the file of the cached function: the
controllers' kernels, which compile these four into themselves, would not see an edit here, so
``auv_hil.controllers.kernel_cache`` drops their cache when this file is newer.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv_hil.model.packing import (  # noqa: F401  (the layout, read by every kernel)
    DAMP,
    DAMPING_KEYS,
    HULL_BOX,
    HULL_H,
    LIN,
    M_A,
    M_RB,
    MINV,
    R_B,
    R_G,
    SIN_MARGIN,
    SIZE,
    SURFACE_Z,
    B,
    W,
    pack_current,
    pack_model,
)


@njit(cache=True)
def coriolis_add(M, v, C):
    """C += C(v) for the symmetric inertia M (6x6), Fossen 2011 eq. 3.46 / 6.43:

    C(v) = [[0, -S(a)], [-S(a), -S(b)]],  a = M11 v1 + M12 v2,  b = M21 v1 + M22 v2,

    with M symmetrised first; skew-symmetric, so v^T C(v) v = 0. As ``dynamics.m2c``."""
    a = np.zeros(3)
    b = np.zeros(3)
    for i in range(3):
        for j in range(6):
            a[i] += 0.5 * (M[i, j] + M[j, i]) * v[j]
            b[i] += 0.5 * (M[3 + i, j] + M[j, 3 + i]) * v[j]
    # -S(z) with S(z) = [[0, -z2, z1], [z2, 0, -z0], [-z1, z0, 0]] into the three blocks
    for (r0, c0, z) in ((0, 3, a), (3, 0, a), (3, 3, b)):
        C[r0 + 0, c0 + 1] += z[2]
        C[r0 + 0, c0 + 2] -= z[1]
        C[r0 + 1, c0 + 0] -= z[2]
        C[r0 + 1, c0 + 2] += z[0]
        C[r0 + 2, c0 + 0] += z[1]
        C[r0 + 2, c0 + 1] -= z[0]


@njit(cache=True)
def damping_add(p, v, C):
    """C += D(v) = D_L + D_n(v), the damping of ``dynamics.damping``: D(v) v = -[X_u u +
    X_uu |u| u, ...], linear terms from ``p[LIN]``, the quadratic ones (with the cross terms
    Y_rr, Z_qq, M_ww, N_vv; roll on |p|) from ``p[DAMP]``."""
    Xuu, Yvv, Zww, Kpp, Mqq, Nrr, Yrr, Zqq, Mww, Nvv = p[DAMP]
    lin = p[LIN]
    u, vv, w, pp, q, r = abs(v[0]), abs(v[1]), abs(v[2]), abs(v[3]), abs(v[4]), abs(v[5])
    for i in range(6):
        C[i, i] -= lin[i]
    C[0, 0] -= Xuu * u
    C[1, 1] -= Yvv * vv
    C[1, 5] -= Yrr * r
    C[2, 2] -= Zww * w
    C[2, 4] -= Zqq * q
    C[3, 3] -= Kpp * pp
    C[4, 2] -= Mww * w
    C[4, 4] -= Mqq * q
    C[5, 1] -= Nvv * vv
    C[5, 5] -= Nrr * r


@njit(cache=True)
def rotation_zyx(phi, th, psi, R):
    """R = R_zyx(phi, theta, psi), body -> NED (3x3; Fossen 2011, eq. 2.18), as
    ``kinematics.Rzyx``; R may be a view (the top-left block of J)."""
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    R[0, 0] = cpsi * cth
    R[0, 1] = -spsi * cphi + cpsi * sth * sphi
    R[0, 2] = spsi * sphi + cpsi * cphi * sth
    R[1, 0] = spsi * cth
    R[1, 1] = cpsi * cphi + sphi * sth * spsi
    R[1, 2] = -cpsi * sphi + sth * spsi * cphi
    R[2, 0] = -sth
    R[2, 1] = cth * sphi
    R[2, 2] = cth * cphi


@njit(cache=True)
def kinematics(p, eta, Jm):
    """Jm = J(eta) = blkdiag(R_zyx(Theta), T(Theta)) (6x6, NED <- body; Fossen 2011, eqs. 2.18,
    2.29, 2.40), entry for entry as ``kinematics.J``. Returns False, leaving Jm unspecified, when
    |cos theta| < ``p[SIN_MARGIN]`` (T is singular at theta = +-pi/2)."""
    phi, th, psi = eta[3], eta[4], eta[5]
    cphi, sphi, cth = math.cos(phi), math.sin(phi), math.cos(th)
    if abs(cth) < p[SIN_MARGIN]:
        return False
    tth = math.tan(th)
    Jm[:, :] = 0.0
    rotation_zyx(phi, th, psi, Jm[0:3, 0:3])
    Jm[3, 3] = 1.0
    Jm[3, 4] = sphi * tth
    Jm[3, 5] = cphi * tth
    Jm[4, 4] = cphi
    Jm[4, 5] = -sphi
    Jm[5, 4] = sphi / cth
    Jm[5, 5] = cphi / cth
    return True


@njit(cache=True)
def restoring(p, eta, g):
    """g = g(eta), restoring forces and moments of a submerged body (Fossen 2011, eq. 4.6;
    body FRD, N and N m); heave row -(W - B) cos(theta) cos(phi). As ``dynamics.restoring``."""
    Wt, Bt = p[W], p[B]
    xg, yg, zg = p[R_G]
    xb, yb, zb = p[R_B]
    phi, th = eta[3], eta[4]
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    g[0] = (Wt - Bt) * sth
    g[1] = -(Wt - Bt) * cth * sphi
    g[2] = -(Wt - Bt) * cth * cphi
    g[3] = -(yg * Wt - yb * Bt) * cth * cphi + (zg * Wt - zb * Bt) * cth * sphi
    g[4] = (zg * Wt - zb * Bt) * sth + (xg * Wt - xb * Bt) * cth * cphi
    g[5] = -(xg * Wt - xb * Bt) * cth * sphi - (yg * Wt - yb * Bt) * sth


@njit(cache=True)
def current_velocity(c, t, out):
    """Current velocity nu_c(t) in body FRD (m/s) from ``pack_current``, as ``Current.nu_c``."""
    out[:] = 0.0
    if c[0] == 2.0:
        u = c[1] * math.cos(c[2] * t) + c[3]
        out[0] = u
        out[1] = u
        out[2] = c[1] * math.sin(c[2] * t) + (c[3] if c[4] == 1.0 else 0.0)
    elif c[0] == 1.0:
        out[0] = c[5]
        out[1] = c[6]
        out[2] = c[7]


@njit(cache=True)
def acceleration(p, tau, nu, nur, g, out, at):
    """out[at:at + 6] = nu_dot = M^-1 (tau - C_RB(nu) nu - (C_A(nu_r) + D(nu_r)) nu_r - g), paper
    eq. (2) with nu_r = nu - nu_c and the restoring forces g given (Euler or quaternion form)."""
    Crb = np.zeros((6, 6))
    coriolis_add(p[M_RB].reshape(6, 6), nu, Crb)
    Cad = np.zeros((6, 6))
    coriolis_add(p[M_A].reshape(6, 6), nur, Cad)
    damping_add(p, nur, Cad)
    rhs = np.empty(6)
    for i in range(6):
        c = 0.0
        a = 0.0
        for j in range(6):
            c += Crb[i, j] * nu[j]
            a += Cad[i, j] * nur[j]
        rhs[i] = tau[i] - c - a - g[i]
    Minv = p[MINV].reshape(6, 6)
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += Minv[i, j] * rhs[j]
        out[at + i] = acc


@njit(cache=True)
def rotation_quat(q, R):
    """R = R(q), body -> NED (Fossen 2011, eq. 2.72), as ``kinematics.Rquat``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - z * w)
    R[0, 2] = 2.0 * (x * z + y * w)
    R[1, 0] = 2.0 * (x * y + z * w)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - x * w)
    R[2, 0] = 2.0 * (x * z - y * w)
    R[2, 1] = 2.0 * (y * z + x * w)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def restoring_quat(p, R, g, frac):
    """g from the rotation R = R(q) (Fossen 2011, eq. 4.5) with the buoyancy scaled by the
    submerged fraction ``frac``: k = R^T e_z, g = -[(W - f B) k; (W r_g - f B r_b) x k], as
    ``rk4.restoring_quat``."""
    Wt, Bt = p[W], frac * p[B]
    rg, rb = p[R_G], p[R_B]
    k0, k1, k2 = R[2, 0], R[2, 1], R[2, 2]
    a0 = Wt * rg[0] - Bt * rb[0]
    a1 = Wt * rg[1] - Bt * rb[1]
    a2 = Wt * rg[2] - Bt * rb[2]
    g[0] = -((Wt - Bt) * k0)
    g[1] = -((Wt - Bt) * k1)
    g[2] = -((Wt - Bt) * k2)
    g[3] = -(a1 * k2 - a2 * k1)
    g[4] = -(a2 * k0 - a0 * k2)
    g[5] = -(a0 * k1 - a1 * k0)


@njit(cache=True)
def submerged_fraction(p, depth):
    """The part of the hull under water with its CB ``depth`` m below the surface, as
    ``dynamics.submerged_fraction`` (a level box or horizontal cylinder ``p[HULL_H]`` tall)."""
    h = p[HULL_H]
    if depth >= 0.5 * h:
        return 1.0
    sub = min(max(depth + 0.5 * h, 0.0), h)
    if p[HULL_BOX] == 1.0:
        return sub / h
    a = 2.0 * math.acos(1.0 - 2.0 * sub / h)
    return (a - math.sin(a)) / (2.0 * math.pi)


@njit(cache=True)
def _deriv_quat(p, s, tau, nuc, surface_z, ds):
    """ds = [R(q) nu_1; T(q) nu_2; M^-1 (f tau - C_RB(nu) nu - (C_A + D)(nu_r) nu_r - g(q, f))]
    for s = [p; q; nu] (13), f the submerged fraction at the CB's depth s[2] - surface_z; as
    ``rk4.state_derivative_quat``; defined for every attitude."""
    q = s[3:7]
    nu = s[7:13]
    frac = submerged_fraction(p, s[2] - surface_z)
    R = np.empty((3, 3))
    rotation_quat(q, R)
    g = np.empty(6)
    restoring_quat(p, R, g, frac)
    for i in range(3):
        ds[i] = R[i, 0] * nu[0] + R[i, 1] * nu[1] + R[i, 2] * nu[2]
    w, x, y, z = q[0], q[1], q[2], q[3]
    om0, om1, om2 = nu[3], nu[4], nu[5]
    ds[3] = 0.5 * (-x * om0 - y * om1 - z * om2)
    ds[4] = 0.5 * (w * om0 - z * om1 + y * om2)
    ds[5] = 0.5 * (z * om0 + w * om1 - x * om2)
    ds[6] = 0.5 * (-y * om0 + x * om1 + w * om2)
    if frac == 1.0:
        acceleration(p, tau, nu, nu - nuc, g, ds, 7)
    else:
        acceleration(p, frac * tau, nu, nu - nuc, g, ds, 7)


@njit(cache=True)
def rk4_quat_steps(p, c, s, tau, t0, dt, n, out):
    """The plant: n RK4 steps of length dt (s) of s = [p; q; nu] from t0 under the held wrench
    tau into ``out``, q renormalised after each step (``rk4.rk4_step_quat``); the water ``c``
    (``pack_current``) holds the current and the free surface.

    Returns the number of steps completed: fewer than n only when a step produced a non-finite
    state (``out`` then holds the last good state). No attitude is singular here."""
    k1 = np.empty(13)
    k2 = np.empty(13)
    k3 = np.empty(13)
    k4 = np.empty(13)
    tmp = np.empty(13)
    c0 = np.empty(6)
    ch = np.empty(6)
    c1 = np.empty(6)
    out[:] = s
    zs = c[SURFACE_Z]
    for st in range(n):
        t = t0 + st * dt
        current_velocity(c, t, c0)
        current_velocity(c, t + 0.5 * dt, ch)
        current_velocity(c, t + dt, c1)
        _deriv_quat(p, out, tau, c0, zs, k1)
        tmp[:] = out + 0.5 * dt * k1
        _deriv_quat(p, tmp, tau, ch, zs, k2)
        tmp[:] = out + 0.5 * dt * k2
        _deriv_quat(p, tmp, tau, ch, zs, k3)
        tmp[:] = out + dt * k3
        _deriv_quat(p, tmp, tau, c1, zs, k4)
        tmp[:] = out + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        nq = math.sqrt(tmp[3] ** 2 + tmp[4] ** 2 + tmp[5] ** 2 + tmp[6] ** 2)
        for i in range(3, 7):
            tmp[i] /= nq
        for i in range(13):
            if not math.isfinite(tmp[i]):
                return st
        out[:] = tmp
    return n
