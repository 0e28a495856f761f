"""A Kalman filter on the INS in front of MPC1: the vehicle's own model, and a disturbance.

The velocity-form MPC feeds back dnu_k = nu_k - nu_{k-1} and dy_k = H_k nu_{k-1}: the difference
of two velocity samples carries sqrt(2) times the INS's velocity noise, and the controller
answers it as if the hull had been pushed. This extended Kalman filter smooths the state with
the vehicle's model (paper eqs. 1-2) and the wrench it was given. The state is
x = [eta; nu; d] (NED m, rad; body FRD m/s, rad/s; m/s^2, rad/s^2), d the unmodelled body
acceleration (the current's drag, a buoyancy offset, model error), a random walk:

    nu_k  = nu_{k-1} + Ts (M^-1 (tau_{k-1} - C(nu) nu - D(nu) nu - g(eta)) + d)
    eta_k = eta_{k-1} + Ts J(eta_m) (nu_{k-1} + nu_k) / 2,    d_k = d_{k-1} + w_k

evaluated at the last estimate, with C_A and D on the velocity relative to a current nu_c (its
linear part, body FRD m/s), a random walk too; eta_m is the attitude at the step's middle (the
kinematics to second order on a turning hull). The Jacobian d(nu_dot)/d(eta, nu, nu_c) is
taken by central differences (``kernels="compiled"``: ``controllers.compiled.filter_model``;
``"numpy"``: the reference, ``model.dynamics``). w_k is white with sigma
``jerk`` Ts per axis (``jerk`` in m/s^3, rad/s^3: how fast the disturbance may change), the
current's with sigma ``current_rate`` Ts (m/s^2); the INS
noise is white with the 12 sigmas ``ins_sigma`` (m, rad, m/s, rad/s). A larger ``jerk`` follows
a turning current sooner and smooths less.
"""

from __future__ import annotations

import numpy as np

from auv_hil.errors import ConfigError, NumericalError
from auv_hil.model.dynamics import Model, nu_dot
from auv_hil.model.kinematics import J
from auv_hil.model.packing import check_kernels, pack_model

NX = 21
_H = np.hstack((np.eye(12), np.zeros((12, NX - 12))))   # the INS measures eta and nu


class DisturbanceEKF:
    """The filter of the module docstring for ``model`` at the period ``Ts`` (s)."""

    def __init__(self, model: Model, Ts: float, ins_sigma: tuple[float, ...],
                 jerk: float | tuple[float, ...], current_rate: float = 0.1,
                 kernels: str = "compiled") -> None:
        sig = np.asarray(ins_sigma, float)
        j = np.broadcast_to(np.asarray(jerk, float), (6,))
        if sig.shape != (12,) or not np.all(sig > 0) or not np.all(np.isfinite(sig)):
            raise ConfigError(f"ins_sigma must be 12 finite sigmas > 0 (eta then nu), got "
                              f"{ins_sigma}")
        if not (np.all(j > 0) and np.all(np.isfinite(j))):
            raise ConfigError(f"jerk must be > 0 and finite (m/s^3, rad/s^3), got {jerk}")
        if not (current_rate > 0 and np.isfinite(current_rate)):
            raise ConfigError(f"current_rate must be > 0 and finite (m/s^2), got {current_rate}")
        self.kernels = check_kernels(kernels)
        self._packed = pack_model(model) if kernels == "compiled" else None
        self.model, self.Ts = model, float(Ts)
        self.R = np.diag(sig ** 2)
        self.Q = np.zeros((NX, NX))
        self.Q[12:15, 12:15] = (current_rate * self.Ts) ** 2 * np.eye(3)
        self.Q[15:, 15:] = np.diag((j * self.Ts) ** 2)
        self.reset()

    def reset(self) -> None:
        """No estimate: the next measurement starts the filter, with no disturbance known."""
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None

    def _accel(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
               c: np.ndarray) -> np.ndarray:
        return nu_dot(self.model, eta, nu, tau, np.concatenate((c, np.zeros(3))))

    def model_at(self, y: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """nu_dot (6,) at y = [eta; nu; nu_c] (15,) under tau, and d(nu_dot)/dy (6, 15)."""
        a0 = self._accel(y[:6], y[6:12], tau, y[12:15])
        Fa = np.empty((6, 15))
        for i in range(15):
            h = (1e-6 if i < 6 else 1e-5) * max(1.0, abs(y[i]))
            hi, lo = y.copy(), y.copy()
            hi[i] += h
            lo[i] -= h
            Fa[:, i] = (self._accel(hi[:6], hi[6:12], tau, hi[12:15])
                        - self._accel(lo[:6], lo[6:12], tau, lo[12:15])) / (2 * h)
        return a0, Fa

    def update(self, eta: np.ndarray, nu: np.ndarray,
               tau_applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured (eta_k, nu_k) and the wrench applied over the last period tau_{k-1}
        (N, N m) -> the filtered (eta_k, nu_k)."""
        z = np.concatenate((eta, nu))
        if self.x is None:
            self.x = np.concatenate((z, np.zeros(NX - 12)))
            self.P = np.zeros((NX, NX))
            self.P[:12, :12] = self.R
            self.P[12:15, 12:15] = 0.25 * np.eye(3)
            self.P[15:, 15:] = 1e-4 * np.eye(6)
            return eta.copy(), nu.copy()
        x, P, Ts = self.x, self.P, self.Ts
        tau = np.asarray(tau_applied, float)
        if self._packed is not None:
            from auv_hil.controllers import compiled  # numba: only on the compiled path

            x, P, ok = compiled.filter_update(self._packed, x, P, z, tau, Ts, self.Q, self.R)
            if not ok:
                raise NumericalError(f"INS filter: pitch {x[4]:.4f} rad at the kinematic "
                                     "singularity")
            self.x, self.P = x, P
            return x[:6].copy(), x[6:12].copy()
        e0, n0, c, d = x[:6], x[6:12], x[12:15], x[15:]
        a0, Fa = self.model_at(x[:15], tau)
        # the velocity step by the linearly implicit Euler rule, stable for the stiff modes
        Wi = np.linalg.inv(np.eye(6) - Ts * Fa[:, 6:12])
        n1 = n0 + Ts * (Wi @ (a0 + d))
        # the kinematics at the step's middle attitude: second order on a turning hull
        margin = self.model.pitch_margin
        Jk = J(e0 + 0.5 * Ts * J(e0, margin) @ (0.5 * (n0 + n1)), margin)
        e1 = e0 + 0.5 * Ts * Jk @ (n0 + n1)
        F = np.eye(NX)
        F[6:12, :15] += Ts * (Wi @ Fa)
        F[6:12, 15:] = Ts * Wi
        F[:6, :] += 0.5 * Ts * Jk @ (F[6:12, :] + np.eye(NX)[6:12])
        x = np.concatenate((e1, n1, c, d))
        P = F @ P @ F.T + self.Q
        S = P[:12, :12] + self.R
        K = np.linalg.solve(S, P[:12, :]).T          # (NX, 12)
        x = x + K @ (z - x[:12])
        IKH = np.eye(NX) - K @ _H
        P = IKH @ P @ IKH.T + K @ self.R @ K.T      # Joseph form: symmetric, positive
        self.x, self.P = x, P
        return x[:6].copy(), x[6:12].copy()
