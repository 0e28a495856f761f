"""Compiled (numba) fast paths of the three controllers: the same QPs as the reference code.

What the reference does with general matrices, this does with the structure of the model:

* A_k = I - M^-1 (C(nu) + D(nu)) Ts and H_k = J(eta) Ts from the model kernels of
  ``auv_hil.model.compiled`` (the ones the plant integrates; C, D and J written out entry by
  entry, no 6x6 skew products), on the packed model ``pack_model(model)``;
* At^i = [[A^i, 0], [H S_i, I]] with S_i = sum_{j<i} A^j: N small products, no matrix powers;
* the stage weight is diagonal, so the condensed Hessian is a sum of weighted block products;
* the state-dependent DARE is solved by Newton-Kleinman (Hewer) iterations warm-started from the
  previous step's P, each Lyapunov (Stein) equation by Smith's doubling. The iteration runs to
  1e-13 relative, so P equals the exact solution to rounding; when it does not converge (first
  step, after a reset, a closed loop that is not stable under the warm start) the caller falls
  back to scipy's exact solver.

The kernels here compile the model's kernels into themselves: their cache is dropped when the
model's source is newer (``auv_hil.controllers.kernel_cache``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from auv_hil.controllers.kernel_cache import drop_stale
from auv_hil.model.compiled import M_A, M_RB, MINV, coriolis_add, damping_add, kinematics
from auv_hil.model.packing import DAMP

drop_stale()   # before numba loads any of the kernels below from its cache

JAC_STEP = 1e-6
"""Central-difference step of ``jacobian_A`` (m/s, rad/s), as ``auv_hil.model.lpv``'s."""


@njit(cache=True)
def cd_matrix(p, nu):
    """C_RB(nu) + C_A(nu) + D(nu) (6x6) at one velocity nu, from the packed model p
    (``auv_hil.model.compiled.pack_model``): the controllers do not know the current."""
    CD = np.zeros((6, 6))
    coriolis_add(p[M_RB].reshape(6, 6), nu, CD)
    coriolis_add(p[M_A].reshape(6, 6), nu, CD)
    damping_add(p, nu, CD)
    return CD


@njit(cache=True)
def lpv_AH(p, eta, nu, Ts):
    """A_k = I - M^-1 (C(nu) + D(nu)) Ts and H_k = J(eta) Ts (paper eqs. 13-14), Ts in s.
    Returns (A, H, ok); ok is False near the pitch singularity (H is then zero)."""
    A = np.eye(6) - (p[MINV].reshape(6, 6) @ cd_matrix(p, nu)) * Ts
    H = np.zeros((6, 6))
    if not kinematics(p, eta, H):
        return A, np.zeros((6, 6)), False
    return A, H * Ts, True


@njit(cache=True)
def jacobian_A(p, nu, Ts):
    """A_k = I - M^-1 Ts d[(C(nu) + D(nu)) nu]/d nu at nu, as ``auv_hil.model.lpv.jacobian_A``
    takes it: the Coriolis terms from their basis C(e_i) (C is linear in nu), the damping term
    by term as the central difference of step JAC_STEP gives it (exact for the quadratic terms
    away from zero speed)."""
    Jf = np.zeros((6, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = 1.0
        Ti = np.zeros((6, 6))
        coriolis_add(p[M_RB].reshape(6, 6), e, Ti)
        coriolis_add(p[M_A].reshape(6, 6), e, Ti)
        Jf += nu[i] * Ti
        Jf[:, i] += Ti @ nu
    h = JAC_STEP
    g = (np.abs(nu + h) * (nu + h) - np.abs(nu - h) * (nu - h)) / (2.0 * h)
    # the damping's D(v) v as damping_add builds D: diagonal lin + X_uu |u| ... and the cross
    # terms; its Jacobian puts g(x) = d(|x| x)/dx for |x|
    Jd = np.zeros((6, 6))
    damping_add(p, np.zeros(6), Jd)                        # -lin on the diagonal
    Xuu, Yvv, Zww, Kpp, Mqq, Nrr, Yrr, Zqq, Mww, Nvv = p[DAMP]
    Jd[0, 0] -= Xuu * g[0]
    Jd[1, 1] -= Yvv * g[1]
    Jd[1, 5] -= Yrr * g[5]
    Jd[2, 2] -= Zww * g[2]
    Jd[2, 4] -= Zqq * g[4]
    Jd[3, 3] -= Kpp * g[3]
    Jd[4, 2] -= Mww * g[2]
    Jd[4, 4] -= Mqq * g[4]
    Jd[5, 1] -= Nvv * g[1]
    Jd[5, 5] -= Nrr * g[5]
    Jf += Jd
    return np.eye(6) - (p[MINV].reshape(6, 6) @ Jf) * Ts


@njit(cache=True)
def scheduled_As(p, nu, V, Ts):
    """A_0 .. A_{N-1} of ``scheduled`` (S1), (N, 6, 6): the Jacobian at nu, then at
    nu + V_j - V_0 for the previewed node velocities V (N, 6)."""
    N = V.shape[0]
    As = np.empty((N, 6, 6))
    As[0] = jacobian_A(p, nu, Ts)
    for j in range(1, N):
        As[j] = jacobian_A(p, nu + V[j] - V[0], Ts)
    return As


@njit(cache=True)
def scheduled_prediction(As, B, H, x0, N, Nu, w, ff):
    """``auv_hil.controllers.scheduled.scheduled_prediction``'s free response (N, 6), move
    matrix (6N, 6Nu), terminal state (18) and its move rows (18, 6Nu), along As (N, 6, 6) with
    the feed-forward moves ff (N, 6; zeros: none)."""
    nz = 6 * Nu
    nc = 19 + nz
    S = np.zeros((18, nc))
    S[:, 0] = x0
    free = np.empty((N, 6))
    G = np.empty((6 * N, nz))
    for j in range(N):
        dn = np.ascontiguousarray(S[:6])
        dn_next = np.ascontiguousarray(As[j]) @ dn
        dn_next[:, 1] += B @ np.ascontiguousarray(ff[j])
        if j < Nu:
            dn_next[:, 19 + 6 * j:25 + 6 * j] += B
        dy_next = S[6:12] + H @ dn
        y_next = S[12:] + dy_next + w * (H @ dn_next)
        S[:6] = dn_next
        S[6:12] = dy_next
        S[12:] = y_next
        for a in range(6):
            free[j, a] = y_next[a, 0] + y_next[a, 1]
            for c in range(nz):
                G[6 * j + a, c] = y_next[a, 19 + c]
    xN = S[:, 0] + S[:, 1]
    return free, G, xN, np.ascontiguousarray(S[:, 19:])


@njit(cache=True)
def _stein(F, W):
    """X = F^T X F + W by Smith doubling; returns (X, converged)."""
    X = W.copy()
    Fk = F.copy()
    for _ in range(40):
        D = Fk.T @ X @ Fk
        X = X + D
        if not np.isfinite(X).all():
            return X, False
        if np.max(np.abs(D)) <= 1e-15 * np.max(np.abs(X)):
            return X, True
        Fk = Fk @ Fk
        if not np.isfinite(Fk).all():
            return X, False
    return X, False


@njit(cache=True)
def dare_newton(At, Bt, Qx, R, P0):
    """DARE of (At, Bt, Qx, R) by Newton-Kleinman from P0; returns (P, converged)."""
    P = P0.copy()
    if not np.isfinite(P).all():
        return P0, False
    for _ in range(12):
        BtP = Bt.T @ P
        K = np.linalg.solve(R + BtP @ Bt, BtP @ At)
        F = At - Bt @ K
        Pn, ok = _stein(F, Qx + K.T @ R @ K)
        if not ok:
            return P, False
        Pn = 0.5 * (Pn + Pn.T)
        if np.max(np.abs(Pn - P)) <= 1e-13 * np.max(np.abs(Pn)):
            return Pn, True
        P = Pn
    return P, False


@njit(cache=True)
def augmented(A, B, H):
    """At, Bt of eq. (18)."""
    At = np.zeros((12, 12))
    At[:6, :6] = A
    At[6:, :6] = H
    for i in range(6, 12):
        At[i, i] = 1.0
    Bt = np.zeros((12, 6))
    Bt[:6] = B
    return At, Bt


@njit(cache=True)
def augmented_integrated(A, B, H):
    """At, Bt of the integrated output increment: state [dnu; dy; y] (see ``mpc1``)."""
    At = np.zeros((18, 18))
    At[:6, :6] = A
    At[6:12, :6] = H
    At[12:, :6] = H
    for i in range(6):
        At[6 + i, 6 + i] = 1.0
        At[12 + i, 6 + i] = 1.0
        At[12 + i, 12 + i] = 1.0
    Bt = np.zeros((18, 6))
    Bt[:6] = B
    return At, Bt


@njit(cache=True)
def qp_build(A, B, H, x, dy, yref, qdiag, Pt, Rdiag, N, Nu, theta_max, integrated):
    """Hessian, gradient, pitch rows and their bounds of eq. (22) (see ``MPC1.qp_matrices``);
    yref (N x 6) is the reference at k+1 ... k+N. ``integrated``: the output increment is
    integrated over the horizon (H T_i in place of H S_i, the 18-row terminal state)."""
    nz = 6 * Nu
    pows = np.empty((N + 1, 6, 6))
    pows[0] = np.eye(6)
    for i in range(N):
        pows[i + 1] = A @ pows[i]
    HS = np.empty((N + 1, 6, 6))     # H S_i
    HC = np.empty((N + 1, 6, 6))     # H S_i (held increment) or H T_i (integrated)
    S = np.zeros((6, 6))
    T = np.zeros((6, 6))
    HS[0] = S
    HC[0] = S
    for i in range(N):
        S = S + pows[i]
        T = T + S
        HS[i + 1] = H @ S
        HC[i + 1] = H @ T if integrated else HS[i + 1]
    HCB = np.empty((N, 6, 6))
    for i in range(N):
        HCB[i] = HC[i] @ B
    dnu = x[:6]
    y = x[6:]
    Hq = np.zeros((nz, nz))
    fq = np.zeros(nz)
    thr = np.zeros((N, nz))
    thfree = np.zeros(N)
    G = np.zeros((6, nz))
    e = np.zeros(6)
    for i in range(1, N + 1):
        G[:, :] = 0.0
        for j in range(min(i, Nu)):
            G[:, 6 * j:6 * j + 6] = HCB[i - 1 - j]
        free = y + HC[i] @ dnu + i * dy
        e = free - yref[i - 1]
        thr[i - 1] = G[4]
        thfree[i - 1] = free[4]
        if i < N:
            _accumulate(G, e, qdiag, Hq, fq)
    # terminal [dnu_{k+N}; (dy_{k+N} - dybar_{k+N};) y_{k+N} - ybar] with weight Pt
    nt = 18 if integrated else 12
    GT = np.zeros((nt, nz))
    eT = np.empty(nt)
    for j in range(Nu):
        GT[:6, 6 * j:6 * j + 6] = pows[N - 1 - j] @ B
    eT[:6] = pows[N] @ dnu
    if integrated:
        for j in range(Nu):
            GT[6:12, 6 * j:6 * j + 6] = HS[N - 1 - j] @ B
        dyref = yref[N - 1] - yref[N - 2] if N > 1 else np.zeros(6)
        eT[6:12] = dy + HS[N] @ dnu - dyref
    GT[nt - 6:] = G
    eT[nt - 6:] = e
    Hq, fq = _finish(Hq, fq, GT, eT, Pt, Rdiag, Nu)
    return Hq, fq, thr, -theta_max - thfree, theta_max - thfree


@njit(cache=True)
def _finish(Hq, fq, GT, eT, Pt, rdiag, Nu):
    """Add the terminal term GT^T Pt GT (and its gradient) and the move weights to the half-sums
    of the stage costs, and return H = 2 (.) symmetrised and f = 2 (.)."""
    PG = Pt @ GT
    Hq = Hq + GT.T @ PG
    fq = fq + PG.T @ eT
    for j in range(Nu):
        for a in range(6):
            Hq[6 * j + a, 6 * j + a] += rdiag[a]
    return Hq + Hq.T, 2.0 * fq


@njit(cache=True)
def _accumulate(G, e, qdiag, Hq, fq):
    """Hq += G^T diag(q) G, fq += G^T diag(q) e (one stage)."""
    nz = G.shape[1]
    for a in range(6):
        qa = qdiag[a]
        if qa == 0.0:
            continue
        for r in range(nz):
            ga = G[a, r] * qa
            fq[r] += ga * e[a]
            for c in range(nz):
                Hq[r, c] += ga * G[a, c]


@njit(cache=True)
def partial_build(Hk, eta, nu_cmd, yref, qdiag, Pt, rdiag, N, Nu, theta_max):
    """MPC3's QP (see ``mpc3.partial_prediction``): stages eta_{k+i} = eta_k + i Hk nu_{k-1}
    + sum_{l<min(i,Nu)} (i-l) Hk dnu_l, terminal [eta_{k+N} - ybar; nu_{k+N-1}] weighted Pt;
    yref (N x 6) is the reference at k+1 ... k+N."""
    nz = 6 * Nu
    Hq = np.zeros((nz, nz))
    fq = np.zeros(nz)
    thr = np.zeros((N, nz))
    thfree = np.zeros(N)
    G = np.zeros((6, nz))
    Hv = Hk @ nu_cmd
    e = np.zeros(6)
    for i in range(1, N + 1):
        G[:, :] = 0.0
        for j in range(min(i, Nu)):
            G[:, 6 * j:6 * j + 6] = (i - j) * Hk
        free = eta + i * Hv
        e = free - yref[i - 1]
        thr[i - 1] = G[4]
        thfree[i - 1] = free[4]
        if i < N:
            _accumulate(G, e, qdiag, Hq, fq)
    GT = np.zeros((12, nz))
    GT[:6] = G
    for j in range(Nu):
        for a in range(6):
            GT[6 + a, 6 * j + a] = 1.0
    eT = np.empty(12)
    eT[:6] = e
    eT[6:] = nu_cmd
    Hq, fq = _finish(Hq, fq, GT, eT, Pt, rdiag, Nu)
    return Hq, fq, thr, -theta_max - thfree, theta_max - thfree


@njit(cache=True)
def xi_build(E, F, xi, c, yref, qdiag, pT, rdiag, N, Nu, theta_max):
    """MPC2's QP (see ``mpc2.xi_prediction``): xi_{k+i+1} = E xi + F tau_{k+i} + c-part, with
    c = F tau_{k-1} + d the constant input term; stage weight diag(q), terminal pT I on eta;
    yref (N x 6) is the reference at k+1 ... k+N."""
    nz = 6 * Nu
    pows = np.empty((N + 1, 12, 12))
    pows[0] = np.eye(12)
    for i in range(N):
        pows[i + 1] = E @ pows[i]
    T = np.zeros((N + 1, 12, 12))
    for i in range(N):
        T[i + 1] = T[i] + pows[i]
    TF = np.empty((N + 1, 6, 6))
    for m in range(N + 1):
        TF[m] = T[m][:6] @ F
    Hq = np.zeros((nz, nz))
    fq = np.zeros(nz)
    thr = np.zeros((N, nz))
    thfree = np.zeros(N)
    G = np.zeros((6, nz))
    pq = np.full(6, pT)
    for i in range(1, N + 1):
        G[:, :] = 0.0
        for j in range(min(i, Nu)):
            G[:, 6 * j:6 * j + 6] = TF[i - j]
        free = pows[i][:6] @ xi + T[i][:6] @ c
        e = free - yref[i - 1]
        thr[i - 1] = G[4]
        thfree[i - 1] = free[4]
        _accumulate(G, e, qdiag if i < N else pq, Hq, fq)
    Hq, fq = _finish(Hq, fq, np.zeros((0, nz)), np.zeros(0), np.zeros((0, 0)), rdiag, Nu)
    return Hq, fq, thr, -theta_max - thfree, theta_max - thfree
