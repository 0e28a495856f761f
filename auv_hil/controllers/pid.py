"""The benchmark a dynamic-positioning vendor ships: a nonlinear PID with restoring-force
compensation (Fossen 2011, sec. 12.2.5, "PID with acceleration feedforward and gravity
compensation"), behind the same approach planner and target follower as the MPCs.

In NED (eta = [x y z phi theta psi], m and rad) with the errors e = eta - eta_d (angles the
short way) and their rates e_dot = J(eta) nu - eta_d_dot, the commanded acceleration in NED

    a = eta_d_ddot - Kd e_dot - Kp e - Ki int(e),   Kp = w^2, Kd = 2 zeta w, Ki = w^3 / 10

places each axis's closed-loop poles at the bandwidth w (rad/s; zeta = 1: critically damped;
the integral pole a decade below) for a unit mass. The wrench maps it through the vehicle's
mass matrix and compensates the restoring forces:

    tau = M J(eta)^-1 a + g(eta)

(the Coriolis and damping terms are left to the feedback, as in the textbook controller).
eta_d_dot and eta_d_ddot are the finite differences of the reference it is given each period
(the follower's smooth reference: the target's velocity is fed forward). The wrench is clipped
to the same limits as ``mpc1-robust``; while an axis saturates its integral is frozen
(conditional integration: anti-windup).
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.controllers.base import Controller
from auv_hil.controllers.tuning import PIDTuning
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model, restoring
from auv_hil.model.kinematics import J


class PID(Controller):
    """The nonlinear DP PID of the module docstring; solves no QP."""

    def __init__(self, model: Model, Ts: float, tuning: PIDTuning,
                 kernels: str = "compiled") -> None:
        super().__init__(model, Ts)
        if not tuning.bandwidth > 0 or not tuning.zeta > 0 or tuning.ki_ratio < 0:
            raise ConfigError(f"PID needs bandwidth > 0, zeta > 0, ki_ratio >= 0, got "
                              f"{tuning.bandwidth}, {tuning.zeta}, {tuning.ki_ratio}")
        self.tuning, self.kernels = tuning, kernels
        w = tuning.bandwidth
        self.kp, self.kd, self.ki = w * w, 2.0 * tuning.zeta * w, tuning.ki_ratio * w ** 3
        lim = tuning.limits.tau_max
        self.tau_max = None if lim is None else np.asarray(lim, float)
        self._reset()

    def _reset(self) -> None:
        self._int = np.zeros(6)
        self._ref_prev: np.ndarray | None = None
        self._refd_prev: np.ndarray | None = None

    def _step(self, t: float, eta: np.ndarray, nu: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        ref = np.atleast_2d(eta_ref)[0]
        if self._ref_prev is None:
            refd = np.zeros(6)
        else:
            dr = ref - self._ref_prev
            dr[3:] -= 2.0 * math.pi * np.round(dr[3:] / (2.0 * math.pi))
            refd = dr / self.Ts
        refdd = np.zeros(6) if self._refd_prev is None else (refd - self._refd_prev) / self.Ts
        self._ref_prev, self._refd_prev = ref.copy(), refd
        Jm = J(eta, self.model.pitch_margin)
        e = eta - ref
        e[3:] -= 2.0 * math.pi * np.round(e[3:] / (2.0 * math.pi))
        edot = Jm @ nu - refd
        a = refdd - self.kd * edot - self.kp * e - self.ki * self._int
        tau = self.model.M @ np.linalg.solve(Jm, a) + restoring(self.model, eta)
        saturated = np.zeros(6, bool)
        if self.tau_max is not None:
            saturated = np.abs(tau) > self.tau_max
            tau = np.clip(tau, -self.tau_max, self.tau_max)
        # conditional integration: no integral build-up while the wrench saturates
        if not saturated.any():
            self._int += e * self.Ts
        self.info.saturated = bool(saturated.any())
        return tau
