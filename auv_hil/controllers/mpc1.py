"""MPC1: the complete velocity-form LPV-MPC of Jimoh, Yue & Kucukdemiral (2023), eqs. (13)-(23).

Augmented state x_k = [dnu_k; y_k] with dnu_k = nu_k - nu_{k-1} (body, m/s, rad/s) and
y_k = eta_k (NED, m, rad). Model (16)-(18):

    x_{k+1} = At_k x_k + Bt dtau_k + Dt dy_k,   y_k = Gt x_k,
    At_k = [[A_k, 0], [H_k, I]],  Bt = [B; 0],  Dt = [0; I],  Gt = [0 I]

with A_k, B, H_k of eqs. (13)-(14) evaluated at the measured state and dy held constant over the
horizon (eq. 19, dy(k) = 1 (x) dy_k). The QP (22) minimises the cost (21) over
dtau(k) = [dtau_{k|k}; ...; dtau_{k+Nu-1|k}], and tau_k = tau_{k-1} + dtau_{k|k} (eq. 23).

Structure used: At^i = [[A^i, 0], [H S_i, I]] with S_i = sum_{j<i} A^j, so
Gt At^i = [H S_i, I], Gt At^i Bt = H S_i B and Gt At^i Dt = I -- no general matrix powers.

Terminal weight: P solves the DARE of the frozen augmented pair (At_k, Bt) with state weight
Gt^T Q Gt and input weight R, re-solved every step at the measured operating point ("state-dependent
DARE", Table 1); it weights the full terminal augmented error [dnu_{k+N}; y_{k+N} - ybar], i.e. it
is the infinite-horizon LQR cost-to-go of the velocity-form model, so the tail beyond N is priced.

The reference ybar may be held over the horizon (the paper's ybar_k) or previewed, ybar_{k+i|k}
(``base.reference_horizon``; ``auv_hil.controllers.approach`` gives the planned approach).

Output increment (``tuning.output_increment``): "held" is eq. (19) as published, dy_{k+i|k} =
dy_k. It drops the velocity a move builds up: y_{k+i+1} - y_{k+i} = H nu_{k+i} = dy_{k+i} +
H dnu_{k+i}, so a wrench move is predicted to shift the output in proportion to i instead of i^2
and the controller over-reacts to large errors. "integrated" keeps that term: the state becomes
[dnu; dy; y] with dy_{k+1} = dy_k + H_k dnu_k, y_{k+1} = y_k + dy_{k+1}, and the prediction is
y_{k+i} = y_k + i dy_k + H T_i dnu_k + sum_j H T_{i-1-j} B dtau_j with T_i = sum_{m=1..i} S_m.
Its terminal state is [dnu; dy - dybar; y - ybar] (18), weighted by the DARE of that pair.

Velocity model (``tuning.velocity_model``): "factored" is eq. (13) as published, A_k =
I - M^-1 (C(nu_k) + D(nu_k)) Ts; "jacobian" is its linearisation at nu_k, A_k^J (13J,
``auv_hil.model.lpv``), the first-order increment of the velocity update, which the velocity form
dnu_{k+1} = A_k dnu_k + B dtau_k needs. The factored matrix keeps couplings that cancel in
C(nu) nu (on the Naminow-D a sway-to-roll term that grows with the heave speed).

Constraints: the paper's pitch output bound |theta_{k+i|k}| <= theta_max on every predicted step;
optional wrench and wrench-rate limits (off by default). Fallback when the QP fails: hold
tau_{k-1} (dtau = 0), flag it, count it.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from auv_hil.controllers.base import PredictiveController, reference_horizon
from auv_hil.controllers.condense import condensed_cost
from auv_hil.controllers.riccati import dare
from auv_hil.controllers.scheduled import (
    FF_ROWS,
    POSITION_UPDATES,
    ScheduledPrediction,
    feedforward_moves,
    node_velocities,
    schedule,
    scheduled_prediction,
    terminal_target,
)
from auv_hil.controllers.tuning import MPC1_PAPER, MPCTuning
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model
from auv_hil.model.lpv import jacobian_A, lpv_matrices


class Prediction(NamedTuple):
    """Eq. (19): Y = Phi x_k + Gamma dtau(k) + Psi dy_k, plus the terminal dnu rows.

    Phi (6N x 12), Gamma (6N x 6Nu), Psi (6N x 6); dnu_{k+N} = PhiN x_k + GammaN dtau(k)
    with PhiN (6 x 12), GammaN (6 x 6Nu).
    """

    Phi: np.ndarray
    Gamma: np.ndarray
    Psi: np.ndarray
    PhiN: np.ndarray
    GammaN: np.ndarray


def velocity_form_prediction(A: np.ndarray, B: np.ndarray, H: np.ndarray, N: int,
                             Nu: int, integrated: bool = False) -> Prediction:
    """Prediction matrices of eq. (19) from the structure of At_k (see the module docstring);
    ``integrated``: with the output increment integrated over the horizon (S_i -> T_i)."""
    pows = [np.eye(6)]
    for _ in range(N):
        pows.append(A @ pows[-1])
    S = [np.zeros((6, 6))]
    for i in range(N):
        S.append(S[-1] + pows[i])
    if integrated:
        T = [np.zeros((6, 6))]
        for i in range(N):
            T.append(T[-1] + S[i + 1])
        S = T
    HSB = [H @ S[i] @ B for i in range(N)]
    Phi = np.zeros((6 * N, 12))
    Gamma = np.zeros((6 * N, 6 * Nu))
    Psi = np.zeros((6 * N, 6))
    for i in range(1, N + 1):
        r = slice(6 * (i - 1), 6 * i)
        Phi[r, :6] = H @ S[i]
        Phi[r, 6:] = np.eye(6)
        Psi[r] = i * np.eye(6)
        for j in range(min(i, Nu)):
            Gamma[r, 6 * j:6 * j + 6] = HSB[i - 1 - j]
    PhiN = np.zeros((6, 12))
    PhiN[:, :6] = pows[N]
    GammaN = np.zeros((6, 6 * Nu))
    for j in range(Nu):
        GammaN[:, 6 * j:6 * j + 6] = pows[N - 1 - j] @ B
    return Prediction(Phi, Gamma, Psi, PhiN, GammaN)


def augmented(A: np.ndarray, B: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, ...]:
    """At, Bt, Dt, Gt of eq. (18)."""
    At = np.block([[A, np.zeros((6, 6))], [H, np.eye(6)]])
    Bt = np.vstack((B, np.zeros((6, 6))))
    Dt = np.vstack((np.zeros((6, 6)), np.eye(6)))
    Gt = np.hstack((np.zeros((6, 6)), np.eye(6)))
    return At, Bt, Dt, Gt


def augmented_integrated(A: np.ndarray, B: np.ndarray, H: np.ndarray,
                         w: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """At, Bt of the integrated output increment, state [dnu; dy; y] (18):
    dnu' = A dnu + B dtau, dy' = dy + H dnu, y' = y + dy' + w H dnu' (w of the position
    update, ``scheduled`` (S2): 0 explicit Euler, 1/2 the trapezoid)."""
    Z, eye = np.zeros((6, 6)), np.eye(6)
    At = np.block([[A, Z, Z], [H, eye, Z], [H + w * (H @ A), eye, eye]])
    Bt = np.vstack((B, Z, w * (H @ B)))
    return At, Bt


class MPC1(PredictiveController):
    """Complete velocity-form LPV-MPC (Algorithm 1). No estimator."""

    name = "mpc1"

    def __init__(self, model: Model, Ts: float, tuning: MPCTuning = MPC1_PAPER,
                 kernels: str = "compiled") -> None:
        super().__init__(model, Ts, tuning, kernels)
        self.profile: dict[str, list[float]] | None = None  # set to collect a time breakdown
        self._B = model.Minv * Ts
        if tuning.output_increment not in ("held", "integrated"):
            raise ConfigError(f"output_increment must be 'held' (eq. 19) or 'integrated', got "
                              f"{tuning.output_increment!r}")
        self.integrated = tuning.output_increment == "integrated"
        if tuning.dy_from not in ("position", "velocity"):
            raise ConfigError(f"dy_from must be 'position' (eq. 16) or 'velocity', got "
                              f"{tuning.dy_from!r}")
        if tuning.velocity_model not in ("factored", "jacobian"):
            raise ConfigError(f"velocity_model must be 'factored' (eq. 13) or 'jacobian' (13J), "
                              f"got {tuning.velocity_model!r}")
        self.jacobian = tuning.velocity_model == "jacobian"
        self.scheduled = self._check_scheduling(tuning)
        self._w = POSITION_UPDATES[tuning.position_update]
        nx = 18 if self.integrated else 12
        self._Qx = np.zeros((nx, nx))
        self._Qx[nx - 6:, nx - 6:] = self.Q
        self._reset()

    def _check_scheduling(self, t: MPCTuning) -> bool:
        """Whether the horizon is scheduled along the preview (``scheduled``); raises
        ConfigError for a combination the frozen model (eq. 19) cannot carry."""
        if t.scheduling not in ("frozen", "preview"):
            raise ConfigError(f"scheduling must be 'frozen' (eq. 19) or 'preview' (S1), got "
                              f"{t.scheduling!r}")
        if t.position_update not in POSITION_UPDATES:
            raise ConfigError(f"position_update must be 'euler' or 'trapezoid' (S2), got "
                              f"{t.position_update!r}")
        if t.scheduling == "frozen":
            if t.feedforward or t.position_update != "euler":
                raise ConfigError("feedforward and position_update 'trapezoid' need "
                                  "scheduling 'preview'")
            return False
        if not (self.integrated and self.jacobian):
            raise ConfigError("scheduling 'preview' needs output_increment 'integrated' and "
                              "velocity_model 'jacobian'")
        return True

    @property
    def wants_rows(self) -> bool:
        """Whether the reference should come as the rows r_{k-1} .. r_{k+N+1} (``scheduled``'s
        FF_ROWS besides the horizon's): scheduled along the preview."""
        return self.scheduled

    def _reset(self) -> None:
        self._ff0 = np.zeros(6)              # (F1)'s first move, applied with the QP's
        self.nu_prev: np.ndarray | None = None
        self.eta_prev: np.ndarray | None = None
        self._P: np.ndarray | None = None   # last terminal weight (warm start of the DARE)
        self.dare_fallbacks = 0

    def terminal_weight(self, A: np.ndarray, B: np.ndarray, H: np.ndarray) -> np.ndarray:
        """Terminal weight on [dnu; y - ybar] (12x12; integrated: on [dnu; dy - dybar;
        y - ybar], 18x18): state-dependent DARE, or p I on the output error."""
        if self.tuning.P == "dare":
            At, Bt = (augmented_integrated(A, B, H) if self.integrated
                      else augmented(A, B, H)[:2])
            return dare(At, Bt, self._Qx, self.R)
        n = self._Qx.shape[0]
        P = np.zeros((n, n))
        P[n - 6:, n - 6:] = float(self.tuning.P) * np.eye(6)
        return P

    def output_increment(self, eta: np.ndarray, nu: np.ndarray, Hk: np.ndarray) -> np.ndarray:
        """dy_k: the measured y_k - y_{k-1} (``dy_from = "position"``, eq. 16), or H_k nu_{k-1}
        from the measured velocity (``"velocity"``: the increment the Euler kinematics (3) give,
        with one velocity sample's noise, not the difference of two noisy positions). From a
        reset: 0, or H_k nu_k."""
        if self.tuning.dy_from == "position":
            return eta - (self.eta_prev if self.eta_prev is not None else eta)
        return Hk @ (self.nu_prev if self.nu_prev is not None else nu)

    def qp_matrices(self, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray):
        """Build (H, f, A_c, lo, hi) of eq. (22) at the measured state; updates no history."""
        t = self.tuning
        N = t.N
        A, B, _w, Hk = lpv_matrices(self.model, eta, nu, self.Ts)
        if self.jacobian:
            A = jacobian_A(self.model, nu, self.Ts)
        dnu = nu - (self.nu_prev if self.nu_prev is not None else nu)
        dy = self.output_increment(eta, nu, Hk)
        x = np.concatenate((dnu, eta))
        pr = velocity_form_prediction(A, B, Hk, N, t.Nu, self.integrated)
        free = pr.Phi @ x + pr.Psi @ dy                       # y_{k+i|k} with dtau = 0
        refs = reference_horizon(eta_ref, N)
        e = free - refs.ravel()
        Pt = self.terminal_weight(A, B, Hk)
        G = pr.Gamma
        GT = np.vstack((pr.GammaN, G[-6:]))                   # terminal [dnu; y] rows
        eT = np.concatenate((pr.PhiN @ x, e[-6:]))
        if self.integrated:                                   # ... and dy_{k+N} - dybar
            held = velocity_form_prediction(A, B, Hk, N, t.Nu)
            dyref = refs[-1] - refs[-2] if N > 1 else np.zeros(6)
            GT = np.vstack((pr.GammaN, held.Gamma[-6:], G[-6:]))
            eT = np.concatenate((pr.PhiN @ x, dy + held.Phi[-6:, :6] @ dnu - dyref, e[-6:]))
        Hq, fq = condensed_cost(G, e, GT, eT, self.Q, Pt, self.Rbar)
        th = t.theta_max
        lo_u, hi_u = self.limits.bounds(self.tau_prev)
        Ac = np.vstack((G[4::6], self.limits.A))
        lo = np.concatenate((-th - free[4::6], lo_u))
        hi = np.concatenate((th - free[4::6], hi_u))
        return Hq, fq, Ac, lo, hi

    def qp_matrices_scheduled(self, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray):
        """The QP of eq. (22) scheduled along the preview, with (S2) and (F1) as tuned
        (``auv_hil.controllers.scheduled``); both kernels: the compiled one takes the
        Jacobians and the DARE from ``compiled``."""
        t = self.tuning
        N, Nu, w = t.N, t.Nu, self._w
        B = self._B
        prof = self.profile
        t0 = time.perf_counter()
        ref = np.asarray(eta_ref, float)
        rows = ref if ref.shape == (N + FF_ROWS, 6) else None
        refs = rows[2:N + 2] if rows is not None else reference_horizon(ref, N)
        if self.kernels == "compiled":
            from auv_hil.controllers import compiled
            A, Hk, ok = compiled.lpv_AH(self._packed, eta, nu, self.Ts)
            if not ok:   # let the reference raise its clear pitch-singularity error
                lpv_matrices(self.model, eta, nu, self.Ts)
        else:
            Hk = lpv_matrices(self.model, eta, nu, self.Ts)[3]
            jac = lambda v: jacobian_A(self.model, v, self.Ts)  # noqa: E731
        nubar = node_velocities(rows, Hk, w) if rows is not None else None
        dnu = nu - (self.nu_prev if self.nu_prev is not None else nu)
        dy = self.output_increment(eta, nu, Hk)
        if t.dy_from == "position":   # the state's dy is the Euler part of the last move (S2)
            dy = dy - w * (Hk @ dnu)
        x0 = np.concatenate((dnu, dy, eta))
        fed = nubar if t.feedforward else None
        if self.kernels == "compiled":
            V = nubar[1:N + 1] if nubar is not None else np.zeros((N, 6))
            As = compiled.scheduled_As(self._packed, nu, np.ascontiguousarray(V), self.Ts)
            ff = feedforward_moves(As, B, fed, N)
            pr = ScheduledPrediction(*compiled.scheduled_prediction(
                As, B, Hk, x0, N, Nu, w, np.ascontiguousarray(ff)), ff)
        else:
            As = schedule(jac, nu, nubar, N)
            pr = scheduled_prediction(As, B, Hk, x0, N, Nu, w, fed)
        t1 = time.perf_counter()
        e = pr.free - refs
        eT = pr.xN - terminal_target(rows, nubar if t.feedforward else None, refs, Hk, w)
        Pt = self._terminal_scheduled(As[-1], Hk)
        t2 = time.perf_counter()
        Hq, fq = condensed_cost(pr.G, e.ravel(), pr.GT, eT, self.Q, Pt, self.Rbar)
        if prof is not None:   # the model and its prediction together, as scheduled
            prof["model_us"].append((t1 - t0) * 1e6)
            prof["terminal_us"].append((t2 - t1) * 1e6)
            prof["prediction_us"].append((time.perf_counter() - t2) * 1e6)
        self._ff0 = pr.ff[0]
        lo_u, hi_u = self.limits.bounds(self.tau_prev, pr.ff)
        th = t.theta_max
        Ac = np.vstack((pr.G[4::6], self.limits.A))
        lo = np.concatenate((-th - pr.free[:, 4], lo_u))
        hi = np.concatenate((th - pr.free[:, 4], hi_u))
        return Hq, fq, Ac, lo, hi

    def _terminal_scheduled(self, A: np.ndarray, Hk: np.ndarray) -> np.ndarray:
        """The DARE of the horizon's last pair (A_{N-1}, with the position update), warm
        started from the last step's on the compiled path."""
        if self.tuning.P != "dare":
            return self.terminal_weight(A, self._B, Hk)
        At, Bt = augmented_integrated(A, self._B, Hk, self._w)
        if self.kernels == "compiled":
            return self._warm_dare(At, Bt)
        self._P = dare(At, Bt, self._Qx, self.R)
        return self._P

    def _warm_dare(self, At: np.ndarray, Bt: np.ndarray) -> np.ndarray:
        """The DARE of (At, Bt) by the compiled Newton iteration from the last step's P, and by
        ``riccati.dare`` when there is none or it does not converge (counted in
        ``dare_fallbacks``); kept as the next warm start."""
        from auv_hil.controllers import compiled
        P, conv = (compiled.dare_newton(At, Bt, self._Qx, self.R, self._P)
                   if self._P is not None else (None, False))
        if not conv:
            P = dare(At, Bt, self._Qx, self.R)
            self.dare_fallbacks += 1
        self._P = P
        return P

    def qp_matrices_fast(self, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray):
        """The same QP as :meth:`qp_matrices`, from the compiled path of ``compiled``."""
        from auv_hil.controllers import compiled  # numba: only on the compiled path

        t = self.tuning
        prof = self.profile
        t0 = time.perf_counter() if prof is not None else 0.0
        A, Hk, ok = compiled.lpv_AH(self._packed, eta, nu, self.Ts)
        if self.jacobian:
            A = compiled.jacobian_A(self._packed, nu, self.Ts)
        if prof is not None:
            t1 = time.perf_counter()
            prof["model_us"].append((t1 - t0) * 1e6)
        if not ok:  # let the reference raise its clear pitch-singularity error
            return self.qp_matrices(eta, nu, eta_ref)
        dnu = nu - (self.nu_prev if self.nu_prev is not None else nu)
        dy = self.output_increment(eta, nu, Hk)
        if t.P == "dare":
            At, Bt = (compiled.augmented_integrated(A, self._B, Hk) if self.integrated
                      else compiled.augmented(A, self._B, Hk))
            P = self._warm_dare(At, Bt)
        else:
            P = self.terminal_weight(A, self._B, Hk)
        if prof is not None:
            t2 = time.perf_counter()
            prof["terminal_us"].append((t2 - t1) * 1e6)
        Hq, fq, thr, lo_t, hi_t = compiled.qp_build(
            A, self._B, Hk, np.concatenate((dnu, eta)), dy, reference_horizon(eta_ref, t.N),
            self._qd, P, self._rd, t.N, t.Nu, t.theta_max, self.integrated)
        if prof is not None:
            prof["prediction_us"].append((time.perf_counter() - t2) * 1e6)
        lo_u, hi_u = self.limits.bounds(self.tau_prev)
        if self.limits.rows:
            return (Hq, fq, np.vstack((thr, self.limits.A)), np.concatenate((lo_t, lo_u)),
                    np.concatenate((hi_t, hi_u)))
        return Hq, fq, thr, lo_t, hi_t

    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        if self.scheduled:
            build = self.qp_matrices_scheduled
        else:
            build = self.qp_matrices_fast if self.kernels == "compiled" else self.qp_matrices
        Hq, fq, Ac, lo, hi = build(eta, nu, eta_ref)
        z = self._solve(self.qp, Hq, fq, Ac, lo, hi)
        if self.profile is not None:
            self.profile["qp_us"].append(self.info.solve_us)
        self.nu_prev, self.eta_prev = nu.copy(), eta.copy()
        dtau = np.zeros(6) if z is None else z[:6] + (self._ff0 if self.scheduled else 0.0)
        tau = self.tau_prev + dtau
        self.info.saturated = self.limits.saturated(tau)
        return tau
