"""Approach planning in front of a predictive controller: a docking system never commands a step.

:class:`ApproachController` wraps any :class:`~auv_hil.controllers.base.Controller` behind the
same interface. Whenever the target ``eta_ref`` changes, and on the first step after a reset
(a fresh bridge, a plant restart), it plans an :class:`ApproachPlan` from the *measured* pose to
the target and gives the inner controller the planned reference instead of the step: with
``preview`` on, the plan over the whole horizon, ybar_{k+i|k} = plan(t + i Ts), i = 1..N
(``base.reference_horizon``), else the plan at t, held over the horizon as the paper holds ybar_k.
The offline runner, ``compare``, campaigns and the bridge therefore all get the same approach,
whether the target comes from a scenario's schedule or from an operator.

A target that arrives while the reference is still moving (a streamed or moving target) is
not planned again from rest: the reference continues from the planned pose and velocity and
follows it (:class:`~auv_hil.controllers.follow.Follower`), with the target's velocity fed
forward (given by the operator, or estimated: ``target_motion``). A target that stops arriving
is held.

The plan from rest moves the position on a straight line in space and the attitude on a
straight line in angle space (eta: NED m, rad), each with its own trapezoidal profile s(t) in
[0, 1] from rest to rest, its slowest axis setting its pace: every axis i keeps
|d eta_i / dt| <= speed_i and |d^2 eta_i / dt^2| <= accel_i, and the axes of a group arrive
together. The position does not wait for the heading: a half turn at 0.2 rad/s takes 20 s,
a 3 m move at 0.4 m/s 11.5 s. Angles are planned the short way round (the goal's roll, pitch
and yaw are moved by whole turns to within pi of the measured attitude).
"""

from __future__ import annotations

import math
import time

import numpy as np

from auv_hil.controllers.base import Controller
from auv_hil.controllers.follow import Follower
from auv_hil.controllers.target_motion import TargetMotion
from auv_hil.controllers.tuning import ApproachSettings


def short_way(goal: np.ndarray, start: np.ndarray) -> np.ndarray:
    """``goal`` (6,) with its angles (rad) moved by whole turns to within pi of ``start``."""
    out = np.array(goal, float)
    out[3:] -= 2 * math.pi * np.round((out[3:] - start[3:]) / (2 * math.pi))
    return out


class _Profile:
    """A trapezoidal path parameter s(t) in [0, 1] from rest to rest, its speed and acceleration
    bounds ``v`` (1/s), ``a`` (1/s^2) the tightest of its axes' (a triangle when full speed is
    never reached)."""

    def __init__(self, d: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> None:
        moving = d > 0
        if not moving.any():
            self.v = self.a = 1.0
            self.t_acc = self.duration = 0.0
            return
        self.v = float(np.min(speed[moving] / d[moving]))
        self.a = float(np.min(accel[moving] / d[moving]))
        if self.v * self.v / self.a >= 1.0:      # never reaches full speed: a triangle
            self.t_acc = math.sqrt(1.0 / self.a)
            self.v = self.a * self.t_acc
            self.duration = 2.0 * self.t_acc
        else:
            self.t_acc = self.v / self.a
            self.duration = 1.0 / self.v + self.t_acc

    def s(self, tau: np.ndarray) -> np.ndarray:
        """s at the times tau (s) since the start."""
        tau = np.clip(tau, 0.0, self.duration)
        if self.duration == 0.0:
            return np.ones_like(tau)
        ta, T, v, a = self.t_acc, self.duration, self.v, self.a
        rise = 0.5 * a * tau ** 2
        cruise = 0.5 * a * ta ** 2 + v * (tau - ta)
        fall = 1.0 - 0.5 * a * (T - tau) ** 2
        return np.where(tau < ta, rise, np.where(tau <= T - ta, cruise, fall))

    def sdot(self, tau: float) -> float:
        """ds/dt at the time tau (s) since the start (1/s)."""
        tau = min(max(tau, 0.0), self.duration)
        if self.duration == 0.0:
            return 0.0
        ta, T = self.t_acc, self.duration
        if tau < ta:
            return self.a * tau
        if tau <= T - ta:
            return self.v
        return self.a * (T - tau)


GROUPS = (slice(0, 3), slice(3, 6))
"""The axes planned together: the position [x y z] and the attitude [phi theta psi]."""


class ApproachPlan:
    """eta(t) from ``start`` at ``t0`` (s) to ``goal``: the position on a straight line in space
    and the attitude on a straight line in angle space, each with a trapezoidal s(t) under its
    axes' speed (m/s, rad/s) and acceleration (m/s^2, rad/s^2) limits. The two are not
    synchronised: the position does not wait for a slow turn (nor the turn for a long move),
    as a dynamic-positioning system sets its speed of move and its rate of turn apart."""

    def __init__(self, t0: float, start: np.ndarray, goal: np.ndarray,
                 speed: np.ndarray, accel: np.ndarray) -> None:
        self.t0 = float(t0)
        self.start = np.array(start, float)
        self.goal = short_way(goal, self.start)
        self.delta = self.goal - self.start
        d = np.abs(self.delta)
        speed, accel = np.asarray(speed, float), np.asarray(accel, float)
        self.profiles = [_Profile(d[g], speed[g], accel[g]) for g in GROUPS]
        self.duration = max(p.duration for p in self.profiles)

    def s(self, t: np.ndarray | float) -> np.ndarray:
        """Path parameter in [0, 1] of each axis at time(s) t (s): (6,), or (n, 6)."""
        tau = np.asarray(t, float) - self.t0
        out = np.empty(tau.shape + (6,))
        for g, p in zip(GROUPS, self.profiles, strict=True):
            out[..., g] = p.s(tau)[..., None]
        return out

    def velocity(self, t: float) -> np.ndarray:
        """The planned velocity d eta / dt at time t (6,; m/s, rad/s)."""
        tau = float(t) - self.t0
        sd = np.empty(6)
        for g, p in zip(GROUPS, self.profiles, strict=True):
            sd[g] = p.sdot(tau)
        return sd * self.delta

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """The planned pose at time t (6,), or at each of the times t (n, 6)."""
        return self.start + self.s(t) * self.delta

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.duration


def axis_limits(settings: ApproachSettings) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis speed (m/s, rad/s) and acceleration (m/s^2, rad/s^2) limits of
    ``settings``, (6,) each."""
    return (np.broadcast_to(np.asarray(settings.speed, float), (6,)).copy(),
            np.broadcast_to(np.asarray(settings.accel, float), (6,)).copy())


def planned_duration(start: np.ndarray, goal: np.ndarray,
                     settings: ApproachSettings | None = None) -> float:
    """How long (s) the approach from rest at ``start`` to ``goal`` (6, each) takes under
    ``settings`` (default ``ApproachSettings()``, mpc1-robust's): what campaigns size their
    runs by."""
    speed, accel = axis_limits(settings if settings is not None else ApproachSettings())
    return ApproachPlan(0.0, start, goal, speed, accel).duration


class ApproachController(Controller):
    """``inner`` behind an approach planner (see the module docstring). QP failures, step
    information, the previous wrench and fault injection are the inner controller's."""

    def __init__(self, inner: Controller, settings: ApproachSettings) -> None:
        # no Controller.__init__: every piece of controller state is the inner controller's
        self.inner = inner
        self.model, self.Ts = inner.model, inner.Ts
        self.name = inner.name
        self.settings = settings
        self.speed, self.accel = axis_limits(settings)
        self.N = inner.tuning.N if settings.preview else None
        # MPC1 scheduled along the preview (controllers.scheduled) takes the rows either side
        # of the horizon too: r_{k-1}, r_k, ..., r_{k+N+1}
        self.rows = bool(self.N is not None and getattr(inner, "wants_rows", False))
        self._last: tuple[float, np.ndarray] | None = None   # (t, the reference given at t)
        self.plan: ApproachPlan | Follower | None = None
        self.target: np.ndarray | None = None
        self.target_velocity: np.ndarray | None = None
        """The velocity (6,; m/s, rad/s) the operator gives with the next target, or None:
        estimated from the stream (``target_motion``). Read when a new target arrives."""
        self.target_time: float | None = None
        """When the next target arrived (s, the controller's clock), if before the step that
        sees it (an operator's stream between control instants); None: at the step."""
        self.motion = TargetMotion()
        self.replans = 0
        self._stamp_offset: float | None = None
        """target_time - t at the last target (s): None while targets come without a time,
        taken at the step that saw them."""

    # the inner controller's state, read through
    @property
    def info(self):
        return self.inner.info

    @property
    def qp_failures(self) -> int:
        return self.inner.qp_failures

    @property
    def qp(self):
        return self.inner.qp

    @property
    def tau_prev(self) -> np.ndarray:
        return self.inner.tau_prev

    def __getattr__(self, name: str):
        # anything else (tuning, kernels, profile, ...) is the inner controller's
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self) -> None:
        """Forget the plan too: the next step plans from the pose it measures."""
        self.inner.reset()
        self._reset()

    def _reset(self) -> None:
        self.plan = None
        self.target = None
        self._stamp_offset = None
        self._last = None
        self.motion.reset()

    def inject_qp_failure(self, active) -> None:
        self.inner.inject_qp_failure(active)

    def _step(self, t, eta, nu, eta_ref):  # pragma: no cover -- step() is overridden
        raise NotImplementedError

    def reference(self, t: float, eta_meas: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
        """The reference handed to the inner controller at time t: (N, 6) with preview, else
        (6,); to a controller that ``wants_rows``, the rows at t - Ts, t, ..., t + (N + 1) Ts
        (N + 3, 6). A new target (or none planned yet) is planned from the measured pose when
        the reference is at rest (:class:`ApproachPlan`), and followed from the planned pose and
        velocity when it is moving (:class:`~auv_hil.controllers.follow.Follower`)."""
        target = np.asarray(eta_ref, float)
        if target.shape != (6,):
            raise ValueError(f"eta_ref must be a (6,) target, got shape {target.shape}")
        if self.plan is None or not np.array_equal(target, self.target):
            self._new_target(t, eta_meas, target)
        if isinstance(self.plan, Follower):
            self.plan.set_target(self.motion.t_last, self.target, self.motion.velocity(t),
                                 self.motion.acceleration(t))
            self.plan.advance(t)
            if self.N is None:
                return self.plan.r.copy()
            if not self.rows:
                return self.plan.preview(self.N)
            now, f = self.plan.r.copy(), self.plan
            # the reference's mean velocity over the last period: the target's at its middle
            # (its acceleration included) plus the catching up
            back = f.vg + f.ag * (t - f.tg - 0.5 * self.Ts) + f.rel
            rows = np.vstack((self._before(t, now - back * self.Ts), now,
                              self.plan.preview(self.N + 1)))
        elif self.N is None:
            return self.plan(t)
        elif not self.rows:
            return self.plan(t + self.Ts * np.arange(1, self.N + 1))
        else:
            rows = self.plan(t + self.Ts * np.arange(-1, self.N + 2))   # at rest before t0
        self._last = (t, rows[1].copy())
        return rows

    def _before(self, t: float, guess: np.ndarray) -> np.ndarray:
        """The followed reference one period before t: the one given then, if the last step
        was exactly one period ago (the reference as it went; in-process and lockstep), else
        ``guess`` (a bridge's step times move with its delay prediction)."""
        if self._last is not None and abs(t - self.Ts - self._last[0]) < 1e-6 * self.Ts:
            return self._last[1]
        return guess

    def _new_target(self, t: float, eta_meas: np.ndarray, target: np.ndarray) -> None:
        arrived = t if self.target_time is None else min(float(self.target_time), t)
        self._one_clock(arrived - t if self.target_time is not None else None)
        self.motion.arrive(arrived, target, self.target_velocity)
        plan = self.plan
        if isinstance(plan, Follower):
            plan.advance(t)                 # on the old target up to now, then the new one
            if not plan.at_rest_on_target():
                self.target = target.copy()
                self.replans += 1
                return
            moving = False
        elif plan is not None:
            moving = not plan.done(t)
        else:
            moving = False
        if moving:
            self.plan = Follower(t, plan(t), plan.velocity(t), self.speed, self.accel, self.Ts,
                                 self.motion.velocity(t))
        else:
            self.plan = ApproachPlan(t, eta_meas, target, self.speed, self.accel)
        self.target = target.copy()
        self.replans += 1

    def _one_clock(self, offset: float | None) -> None:
        """Keep a stream on one clock when its targets start or stop coming with the time they
        were sent (``offset``: that time minus the step's, s; None: timed at the step). The
        bridge stamps none until it knows the vehicle's clock (its first TIMESYNC reply, about
        a second in), then all: without this, the first stamped pose came 9 ms after the last
        unstamped one, 20 mm on, and the follower took it for a 5 m/s^2 lurch (800 N, the
        hull rolled 0.2 rad)."""
        last = self._stamp_offset
        if (offset is None) != (last is None):
            self.motion.shift(offset if last is None else -last)
        self._stamp_offset = offset

    def step(self, t: float, eta_meas: np.ndarray, nu_meas: np.ndarray, eta_ref: np.ndarray,
             tau_applied: np.ndarray | None = None) -> np.ndarray:
        """The inner controller's step on the planned reference; ``info.step_us`` is the
        whole step, planning included."""
        t0 = time.perf_counter()
        eta = np.asarray(eta_meas, float)
        ref = np.asarray(eta_ref, float)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(ref))):
            raise ValueError("controller input must be finite (eta, nu, eta_ref)")
        tau = self.inner.step(t, eta, nu_meas, self.reference(float(t), eta, ref), tau_applied)
        self.inner.info.step_us = (time.perf_counter() - t0) * 1e6
        return tau
