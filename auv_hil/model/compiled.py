"""Compiled (numba) RK4 integration of paper eqs. (1)-(2): the plant's hot loop.

Same equations as ``dynamics.state_derivative`` (the readable reference, which the tests compare
this against to 1e-12), written out component by component so numba can compile them:
C(nu) nu = [-a x nu2, -a x nu1 - b x nu2] with a = M11 nu1 + M12 nu2, b = M21 nu1 + M22 nu2
(Fossen 2011 eq. 3.46), D(nu_r) nu_r and g(eta) (eq. 4.6) as in ``dynamics``.
Integrating n steps in one call removes the per-step Python and small-matrix overhead.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model

_KIND = {"none": 0, "constant": 1, "paper": 2}


def pack_model(model: Model) -> np.ndarray:
    """Flat float64 parameter vector of a model for the compiled kernel."""
    d = model.dmp
    damp = [d[k] for k in ("Xuu", "Yvv", "Zww", "Kpp", "Mqq", "Nrr", "Yrr", "Zqq", "Mww",
                           "Nvv")]
    return np.concatenate((model.Minv.ravel(), model.M_RB.ravel(), model.M_A.ravel(),
                           [model.W, model.B], model.r_g, model.r_b, damp,
                           [math.sin(model.pitch_margin)]))


def pack_current(cur: Current) -> np.ndarray:
    """Flat parameter vector of a current model."""
    return np.array([_KIND[cur.kind], cur.V_c, cur.beta_c, cur.d_c,
                     1.0 if cur.offset_on_heave else 0.0, *cur.velocity])


@njit(cache=True)
def _nu_c(c, t, out):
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
def _cnu(M, v, out):
    """out = C(v) v for C built from the symmetric inertia M (Fossen eq. 3.46)."""
    a = np.empty(3)
    b = np.empty(3)
    for i in range(3):
        a[i] = 0.0
        b[i] = 0.0
        for j in range(6):
            a[i] += 0.5 * (M[i, j] + M[j, i]) * v[j]
            b[i] += 0.5 * (M[3 + i, j] + M[j, 3 + i]) * v[j]
    # -a x nu2, -a x nu1 - b x nu2
    out[0] = -(a[1] * v[5] - a[2] * v[4])
    out[1] = -(a[2] * v[3] - a[0] * v[5])
    out[2] = -(a[0] * v[4] - a[1] * v[3])
    out[3] = -(a[1] * v[2] - a[2] * v[1]) - (b[1] * v[5] - b[2] * v[4])
    out[4] = -(a[2] * v[0] - a[0] * v[2]) - (b[2] * v[3] - b[0] * v[5])
    out[5] = -(a[0] * v[1] - a[1] * v[0]) - (b[0] * v[4] - b[1] * v[3])


@njit(cache=True)
def _deriv(p, x, tau, nuc, dx):
    """dx = [J(eta) nu; nu_dot]; returns False when |theta| is too close to pi/2."""
    Minv = p[0:36].reshape(6, 6)
    MRB = p[36:72].reshape(6, 6)
    MA = p[72:108].reshape(6, 6)
    W, B = p[108], p[109]
    xg, yg, zg, xb, yb, zb = p[110], p[111], p[112], p[113], p[114], p[115]
    Xuu, Yvv, Zww, Kpp, Mqq, Nrr, Yrr, Zqq, Mww, Nvv = p[116:126]
    smargin = p[126]
    phi, th, psi = x[3], x[4], x[5]
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if abs(cth) < smargin:
        return False
    u, v, w, pp, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    # eta_dot = J(eta) nu (Fossen eqs. 2.18, 2.29)
    dx[0] = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v \
        + (spsi * sphi + cpsi * cphi * sth) * w
    dx[1] = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v \
        + (-cpsi * sphi + sth * spsi * cphi) * w
    dx[2] = -sth * u + cth * sphi * v + cth * cphi * w
    tth = sth / cth
    dx[3] = pp + sphi * tth * q + cphi * tth * r
    dx[4] = cphi * q - sphi * r
    dx[5] = sphi / cth * q + cphi / cth * r
    nu = x[6:12]
    nur = nu - nuc
    c1 = np.empty(6)
    c2 = np.empty(6)
    _cnu(MRB, nu, c1)
    _cnu(MA, nur, c2)
    ur, vr, wr, pr, qr, rr = nur[0], nur[1], nur[2], nur[3], nur[4], nur[5]
    dn = np.empty(6)  # D(nu_r) nu_r
    dn[0] = -Xuu * abs(ur) * ur
    dn[1] = -(Yvv * abs(vr) * vr + Yrr * abs(rr) * rr)
    dn[2] = -(Zww * abs(wr) * wr + Zqq * abs(qr) * qr)
    dn[3] = -Kpp * abs(pr) * pr
    dn[4] = -(Mww * abs(wr) * wr + Mqq * abs(qr) * qr)
    dn[5] = -(Nvv * abs(vr) * vr + Nrr * abs(rr) * rr)
    g = np.empty(6)
    g[0] = (W - B) * sth
    g[1] = -(W - B) * cth * sphi
    g[2] = -(W - B) * cth * cphi
    g[3] = -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi
    g[4] = (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi
    g[5] = -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += Minv[i, j] * (tau[j] - c1[j] - c2[j] - dn[j] - g[j])
        dx[6 + i] = acc
    return True


@njit(cache=True)
def rk4_steps(p, c, x, tau, t0, dt, n, out):
    """Integrate n RK4 steps of length dt from (t0, x) under the held wrench tau into ``out``.

    Returns the number of steps completed: fewer than n means a step hit the pitch singularity
    or produced a non-finite state (``out`` then holds the last good state)."""
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    tmp = np.empty(12)
    c0 = np.empty(6)
    ch = np.empty(6)
    c1 = np.empty(6)
    out[:] = x
    for s in range(n):
        t = t0 + s * dt
        _nu_c(c, t, c0)
        _nu_c(c, t + 0.5 * dt, ch)
        _nu_c(c, t + dt, c1)
        if not _deriv(p, out, tau, c0, k1):
            return s
        tmp[:] = out + 0.5 * dt * k1
        if not _deriv(p, tmp, tau, ch, k2):
            return s
        tmp[:] = out + 0.5 * dt * k2
        if not _deriv(p, tmp, tau, ch, k3):
            return s
        tmp[:] = out + dt * k3
        if not _deriv(p, tmp, tau, c1, k4):
            return s
        tmp[:] = out + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        for i in range(12):
            if not math.isfinite(tmp[i]):
                return s
        out[:] = tmp
    return n
