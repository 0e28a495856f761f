"""How a streamed target moves: its velocity, from the velocity the operator gives or estimated
from its positions alone.

A target that arrives as a stream (each pose within ``STREAM_GAP_S`` of the last, i.e. at 1 Hz
or faster) is followed with feed-forward of its velocity (``approach.Follower``). Where the
stream carries a velocity (SET_POSITION_TARGET_LOCAL_NED with the velocity fields in its
type_mask), that is used; otherwise a Kalman filter estimates it.

The estimator's assumptions: each of the six axes [x y z phi theta psi] (NED m, rad) moves at a
nearly constant velocity, driven by white acceleration noise of ``ACCEL_SIGMA`` (m/s^2, rad/s^2)
(the discrete white-noise model, Bar-Shalom et al. 2001, sec. 6.3.2); a ground station's
positions are exact to ``POSITION_SIGMA`` (m, rad). It tracks a constant velocity without lag
(a type-2 loop); under an acceleration a its velocity lags, in the steady state, by
``a (K_p / K_v - dt / 2)`` (K_p, K_v its position and velocity gains, dt the interval: 0.62 of
a sample at 10 Hz). The velocity it gives is corrected for that lag with the target's
acceleration (below), by the weight w in [0, 1] of the evidence that the target manoeuvres:
the lag-1 correlation of the filter's innovations on that axis (an exponential average over
about ``INNOVATION_SAMPLES``). A filter whose model fits sees white innovations (w near 0: a
noisy stream at constant velocity keeps the filter's velocity), an unmodelled acceleration
makes them smooth (w near 1). Measured at 10 Hz (docs/tracking.md): on a 0.2 Hz, 0.3 m heave
of exact poses the velocity error falls from 20.8 to 1.5 mm/s RMS. Angles are unwrapped
against the filter's own prediction, so a heading streamed through +-pi is a continuous
turn.

The filter is written out here rather than taken from filterpy: the six axes share one model,
so they share one 2x2 covariance, and filterpy's import (scipy.stats, 1.8 s) would be half of
every service's start-up. ``tests/test_follow.py`` checks it against filterpy's
``KalmanFilter`` with the same model.

A stream that stops arriving (nothing for ``HOLD_AFTER`` intervals) gives velocity 0: the last
target is held. A pose after a longer gap than ``STREAM_GAP_S`` starts a new stream at rest.
"""

from __future__ import annotations

import math

import numpy as np

STREAM_GAP_S = 1.5      # s: a pose later than this after the last starts a new stream
HOLD_AFTER = 2.5        # sample intervals without a pose: the stream has stopped
ACCEL_SIGMA = 0.2       # m/s^2 (rad/s^2): the target's unmodelled acceleration
POSITION_SIGMA = 1e-3   # m (rad): the target's positions as a ground station sends them
INNOVATION_SAMPLES = 10  # samples: the memory of the innovations' correlation (the lag weight)


class TargetMotion:
    """The velocity (6,) of a stream of target poses (see the module docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """No stream: the next pose starts one, at rest."""
        self.x: np.ndarray | None = None    # (2, 6): each axis's position and velocity
        self.P = np.zeros((2, 2))           # their covariance, the same on every axis
        self.t_last: float | None = None
        self.interval: float | None = None
        self.given: np.ndarray | None = None
        self._v_prev: np.ndarray | None = None
        self._v_prev2: np.ndarray | None = None
        self._gap_prev: float | None = None
        self._accel = np.zeros(6)
        self._forget_innovations()

    def arrive(self, t: float, pose: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """A new target ``pose`` (6,) at time t (s), with the operator's ``velocity`` (6,;
        m/s, rad/s; None: estimate it from the poses)."""
        pose = np.asarray(pose, float)
        gap = None if self.t_last is None else t - self.t_last
        # a pose far off the stream's rhythm (less than half its interval after the last: a
        # burst, or a clock that changed) is no evidence of an acceleration, and the gains of
        # so short a step are not the stream's: both are left as they were
        on_rhythm = self.interval is None or gap is None or gap >= 0.5 * self.interval
        if gap is None or gap > STREAM_GAP_S or gap <= 0.0:
            self._start(pose)
        else:
            lag = self._update(pose, gap)
            if on_rhythm:
                self._lag = lag
            self.interval = gap if self.interval is None else 0.7 * self.interval + 0.3 * gap
        self.given = None if velocity is None else np.asarray(velocity, float).copy()
        self.t_last = float(t)
        v = self.filtered_velocity(t) if gap is not None and gap <= STREAM_GAP_S else None
        if v is not None and self._v_prev is not None and gap > 0:
            if on_rhythm:           # the target's acceleration
                self._accel = self._acceleration(v, gap)
        else:
            self._accel = np.zeros(6)
        self._v_prev2 = self._v_prev if v is not None else None
        self._gap_prev = gap
        self._v_prev = v

    def _acceleration(self, v: np.ndarray, gap: float) -> np.ndarray:
        """The acceleration at the newest pose from its velocity v and the last ones (gap s
        since the last): the slope at the newest of the parabola through the last three
        velocities, the operator's or the filter's (exact on a constantly accelerating target,
        and on time where the difference of two is half an interval late). It passes about
        2.5x the velocities' noise, where a difference of two smoothed over ~2 samples passed
        0.6x (measured: docs/tracking.md); that smoothed difference is kept for the first
        samples of a stream and for intervals more than 2x apart."""
        h1, h0, v0 = gap, self._gap_prev, self._v_prev2
        if v0 is None or h0 is None or not 0.5 * h1 <= h0 <= 2.0 * h1:
            return 0.5 * self._accel + 0.5 * (v - self._v_prev) / h1
        return (v * (2 * h1 + h0) / (h1 * (h1 + h0)) - self._v_prev * (h1 + h0) / (h1 * h0)
                + v0 * h1 / (h0 * (h1 + h0)))

    def shift(self, dt: float) -> None:
        """Move the stream's past by ``dt`` (s): its poses were timed on a clock that is
        ``dt`` off the one the next pose is timed on (the bridge's stamps change from the
        control instants to the sent times when the vehicle's clock is first known)."""
        if self.t_last is not None:
            self.t_last += float(dt)

    def acceleration(self, t: float) -> np.ndarray:
        """The target's acceleration at time t (6,): zero without a stream or once it stopped."""
        return self._accel.copy() if np.any(self.velocity(t)) else np.zeros(6)

    def velocity(self, t: float) -> np.ndarray:
        """The target's velocity at time t (6,): zero without a stream or once it stopped;
        the operator's where given, else the filter's corrected for its lag (module
        docstring)."""
        v = self.filtered_velocity(t)
        if self.given is None and self._innov is not None and np.any(v):
            v = v + self.lag_weight() * self._lag * self._accel
        return v

    def lag_weight(self) -> np.ndarray:
        """The weight (6,) of the lag correction: the innovations' lag-1 correlation per
        axis, clipped to [0, 1] (0 before there are two innovations)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.where(self._r0 > 0.0, self._r1 / self._r0, 0.0)
        return np.clip(rho, 0.0, 1.0)

    def filtered_velocity(self, t: float) -> np.ndarray:
        """The velocity at time t as the Kalman filter has it (or the operator's), without
        the lag correction; what the acceleration is estimated from."""
        if self.t_last is None or (self.interval is None and self.given is None):
            return np.zeros(6)
        hold = HOLD_AFTER * (self.interval if self.interval is not None else STREAM_GAP_S)
        if t - self.t_last > min(hold, STREAM_GAP_S):
            return np.zeros(6)
        if self.given is not None:
            return self.given.copy()
        return self.x[1].copy()

    # -- the filter ----------------------------------------------------------------------------
    def _start(self, pose: np.ndarray) -> None:
        self.x = np.vstack((pose, np.zeros(6)))
        self.P = np.diag([POSITION_SIGMA ** 2, 1.0])
        self.interval = None
        self._forget_innovations()

    def _forget_innovations(self) -> None:
        self._lag = 0.0                        # s: the filter's steady-state velocity lag
        self._innov: np.ndarray | None = None  # the last innovation, per axis
        self._r0 = np.zeros(6)                 # the innovations' mean square, averaged
        self._r1 = np.zeros(6)                 # and their lag-1 product

    def _update(self, pose: np.ndarray, dt: float) -> float:
        """One predict (constant velocity over dt, discrete white acceleration noise) and one
        update with the pose, per axis; the covariance in Joseph form. Returns the filter's
        steady-state velocity lag (s) at this step's gains."""
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = ACCEL_SIGMA ** 2 * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        x = F @ self.x
        P = F @ self.P @ F.T + Q
        z = pose.copy()
        z[3:] += 2.0 * math.pi * np.round((x[0, 3:] - z[3:]) / (2.0 * math.pi))
        K = P[:, 0] / (P[0, 0] + POSITION_SIGMA ** 2)         # gain (2,), H = [1 0]
        e = z - x[0]                                          # the innovation per axis
        self.x = x + np.outer(K, e)
        f = 1.0 / INNOVATION_SAMPLES
        self._r0 += f * (e * e - self._r0)
        if self._innov is not None:
            self._r1 += f * (e * self._innov - self._r1)
        self._innov = e
        IKH = np.eye(2) - np.outer(K, [1.0, 0.0])
        self.P = IKH @ P @ IKH.T + POSITION_SIGMA ** 2 * np.outer(K, K)
        # the steady-state velocity lag (s) under an acceleration a is a (K_p / K_v - dt / 2)
        return max(K[0] / K[1] - 0.5 * dt, 0.0) if K[1] > 0.0 else 0.0
