"""A reference that follows a moving target: continued from the planned state, never from rest.

When a new target arrives while the approach is moving (a streamed or moving target), the
reference goes on from where the plan is -- its pose and velocity -- instead of being planned
again from rest at the measured pose. Each axis of eta = [x y z phi theta psi] (NED m, rad) is
a discrete double integrator stepped at the control period Ts, driven toward the target's
predicted pose g(t) = g_k + v_g (t - t_k) + a_g (t - t_k)^2 / 2 (``target_motion`` gives v_g
and a_g). Its velocity is the
target's, fed forward as it changes, plus a catching-up velocity u under the approach's limits
|u_i| <= speed_i, |du_i/dt| <= accel_i: a still target is approached as fast as the limits
allow, a moving one is followed however it moves, and only the catching up is limited.

With e = g(t) - r(t) at the start of a step (so e' = e - u dt), the catching-up velocity it
asks for is the fastest that can still stop in the error left: after the velocity u, n steps
braking at accel a cover a dt^2 n (n + 1) / 2, so
v_stop(e) = a dt (sqrt(1/4 + 2 |e| / (a dt^2)) - 1/2), capped at |e| / dt (the last step lands
on the target). A constant-velocity target is then followed with no steady error, a far or
sudden one is approached at the limits, and angles go the short way. The axes are not
synchronised: a straight-line approach from rest stays ``approach.ApproachPlan``'s.
"""

from __future__ import annotations

import math

import numpy as np

PREVIEW_ACCEL = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
"""Axes on which the preview over the MPC's horizon extrapolates the target's acceleration (on
the others it goes on at the target's velocity). Depth only: in the horizontal plane a target's
acceleration comes with its heading's turn, which the MPC's model, J_k frozen over the
horizon, does not predict, and a curved preview made it cut inside a circle (2.3 mm RMS against
0.06 mm straight, 3.2 m radius at 0.22 m/s); in depth it follows a heave 3x closer (3.8 against
11.6 mm RMS, 0.3 m at 0.12 Hz)."""


MAX_GAP_S = 60.0
"""The longest time the reference is stepped through in one go (s, 600 control periods at
Ts = 0.1 s)."""


class Follower:
    """The reference state (pose ``r``, velocity ``rd``; 6 each) at time ``t`` (s), following
    a target under per-axis ``speed`` and ``accel`` limits on its motion relative to the target,
    at the step ``Ts`` (s). ``velocity`` is the planned velocity it continues from and
    ``target_velocity`` the target's at that instant."""

    def __init__(self, t: float, pose: np.ndarray, velocity: np.ndarray, speed: np.ndarray,
                 accel: np.ndarray, Ts: float, target_velocity: np.ndarray | None = None) -> None:
        self.t, self.Ts = float(t), float(Ts)
        self.speed, self.accel = np.asarray(speed, float), np.asarray(accel, float)
        self.r = np.array(pose, float)
        self.vg = np.zeros(6) if target_velocity is None else np.array(target_velocity, float)
        # the state is the velocity relative to the target's: the target's own velocity (and
        # its changes) are fed forward, only the catching up is limited
        self.rel = np.clip(np.array(velocity, float) - self.vg, -self.speed, self.speed)
        self.g, self.tg, self.ag = self.r.copy(), self.t, np.zeros(6)

    @property
    def rd(self) -> np.ndarray:
        """The reference's velocity (6,; m/s, rad/s)."""
        return self.vg + self.rel

    def set_target(self, t: float, pose: np.ndarray, velocity: np.ndarray,
                   accel: np.ndarray | None = None) -> None:
        """The target is at ``pose`` at time t, moving at ``velocity`` (6,; m/s, rad/s) and
        accelerating at ``accel`` (6,; m/s^2, rad/s^2; None: 0)."""
        self.g, self.vg, self.tg = np.array(pose, float), np.array(velocity, float), float(t)
        self.ag = np.zeros(6) if accel is None else np.array(accel, float)

    def _step(self, r: np.ndarray, rel: np.ndarray, t: float, dt: float, ag: np.ndarray):
        tau = t - self.tg
        vg = self.vg + ag * tau
        e = self.g + (self.vg + 0.5 * ag * tau) * tau - r   # the error at the step's start
        e[3:] -= 2.0 * math.pi * np.round(e[3:] / (2.0 * math.pi))
        a = self.accel
        stop = a * dt * (np.sqrt(0.25 + 2.0 * np.abs(e) / (a * dt * dt)) - 0.5)
        stop = np.minimum(stop, np.abs(e) / dt)
        want = np.clip(np.sign(e) * stop, -self.speed, self.speed)
        rel = rel + np.clip(want - rel, -a * dt, a * dt)
        # the target's own motion over the step exactly (its mean velocity, vg + ag dt / 2):
        # with vg alone the reference trailed an accelerating target by ag dt^2 / 2 a step,
        # 2.3 mm RMS on a heave at 0.2 Hz
        return r + (vg + 0.5 * ag * dt + rel) * dt, rel

    def advance(self, t: float) -> None:
        """Step the reference on to time t (whole control periods; a shorter last step). A gap
        longer than ``MAX_GAP_S`` (a clock that jumped) is not stepped through: the reference
        is put on the target, as the catching up would have left it long before."""
        if t - self.t > MAX_GAP_S:
            self.r = self.g + (self.vg + 0.5 * self.ag * (t - self.tg)) * (t - self.tg)
            self.rel[:] = 0.0
            self.t = float(t)
            return
        while t - self.t > 1e-9:
            dt = min(self.Ts, t - self.t)
            self.r, self.rel = self._step(self.r, self.rel, self.t, dt, self.ag)
            self.t += dt

    def preview(self, n: int) -> np.ndarray:
        """The reference at t + Ts, ..., t + n Ts (n, 6), the target moving as predicted."""
        r, rel, t = self.r.copy(), self.rel.copy(), self.t
        ag = self.ag * PREVIEW_ACCEL
        out = np.empty((n, 6))
        for i in range(n):
            r, rel = self._step(r, rel, t, self.Ts, ag)
            t += self.Ts
            out[i] = r
        return out

    def at_rest_on_target(self, tol: float = 1e-6) -> bool:
        """Whether the reference stands on a still target."""
        e = self.g - self.r
        e[3:] -= 2.0 * math.pi * np.round(e[3:] / (2.0 * math.pi))
        return bool(np.all(np.abs(e) < tol) and np.all(np.abs(self.rel) < tol)
                    and not np.any(self.vg))
