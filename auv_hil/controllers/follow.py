"""A reference that follows a moving target: continued from the planned state, never from rest.

When a new target arrives while the approach is moving (a streamed or moving target), the
reference goes on from where the plan is -- its pose and velocity -- instead of being planned
again from rest at the measured pose. Each axis of eta = [x y z phi theta psi] (NED m, rad) is
a discrete double integrator stepped at the control period Ts, driven toward the target's
predicted pose g(t) = g_k + v_g (t - t_k) (``target_motion`` gives v_g) under the approach's
limits: |d eta_i/dt| <= speed_i and |d^2 eta_i/dt^2| <= accel_i.

With e = g(t) - r(t) at the start of a step, the velocity it asks for is the target's plus the
fastest approach that can still stop in the error left (so e' = e - (v - v_g) dt): after the
velocity v, n steps braking at accel a cover a dt^2 n (n + 1) / 2, so
v_stop(e) = a dt (sqrt(1/4 + 2 |e| / (a dt^2)) - 1/2), capped at |e| / dt (the last step lands
on the target). A constant-velocity target is then followed with no steady error, a far or
sudden one is approached at the limits, and angles go the short way. The axes are not
synchronised: a straight-line approach from rest stays ``approach.ApproachPlan``'s.
"""

from __future__ import annotations

import math

import numpy as np


class Follower:
    """The reference state (pose ``r``, velocity ``rd``; 6 each) at time ``t`` (s), following
    a target under per-axis ``speed`` and ``accel`` limits at the step ``Ts`` (s)."""

    def __init__(self, t: float, pose: np.ndarray, velocity: np.ndarray, speed: np.ndarray,
                 accel: np.ndarray, Ts: float) -> None:
        self.t, self.Ts = float(t), float(Ts)
        self.r = np.array(pose, float)
        self.rd = np.clip(np.array(velocity, float), -speed, speed)
        self.speed, self.accel = np.asarray(speed, float), np.asarray(accel, float)
        self.g, self.vg, self.tg = self.r.copy(), np.zeros(6), self.t

    def set_target(self, t: float, pose: np.ndarray, velocity: np.ndarray) -> None:
        """The target is at ``pose`` at time t, moving at ``velocity`` (6,; m/s, rad/s)."""
        self.g, self.vg, self.tg = np.array(pose, float), np.array(velocity, float), float(t)

    def _step(self, r: np.ndarray, rd: np.ndarray, t: float, dt: float):
        e = self.g + self.vg * (t - self.tg) - r      # the error at the start of the step

        e[3:] -= 2.0 * math.pi * np.round(e[3:] / (2.0 * math.pi))
        a = self.accel
        stop = a * dt * (np.sqrt(0.25 + 2.0 * np.abs(e) / (a * dt * dt)) - 0.5)
        stop = np.minimum(stop, np.abs(e) / dt)
        want = np.clip(self.vg + np.sign(e) * stop, -self.speed, self.speed)
        rd = rd + np.clip(want - rd, -a * dt, a * dt)
        return r + rd * dt, rd

    def advance(self, t: float) -> None:
        """Step the reference on to time t (whole control periods; a shorter last step)."""
        while t - self.t > 1e-9:
            dt = min(self.Ts, t - self.t)
            self.r, self.rd = self._step(self.r, self.rd, self.t, dt)
            self.t += dt

    def preview(self, n: int) -> np.ndarray:
        """The reference at t + Ts, ..., t + n Ts (n, 6), the target moving as predicted."""
        r, rd, t = self.r.copy(), self.rd.copy(), self.t
        out = np.empty((n, 6))
        for i in range(n):
            r, rd = self._step(r, rd, t, self.Ts)
            t += self.Ts
            out[i] = r
        return out

    def at_rest_on_target(self, tol: float = 1e-6) -> bool:
        """Whether the reference stands on a still target."""
        e = self.g - self.r
        e[3:] -= 2.0 * math.pi * np.round(e[3:] / (2.0 * math.pi))
        return bool(np.all(np.abs(e) < tol) and np.all(np.abs(self.rd) < tol)
                    and not np.any(self.vg))
