"""How a streamed target moves: its velocity, from the velocity the operator gives or estimated
from its positions alone, and its acceleration, estimated from its positions.

A target that arrives as a stream (each pose within ``STREAM_GAP_S`` of the last, i.e. at 1 Hz
or faster) is followed with feed-forward of its velocity and acceleration (``follow.Follower``).
Where the stream carries a velocity (SET_POSITION_TARGET_LOCAL_NED with the velocity fields in
its type_mask), that velocity is fed forward as given; the Kalman filter (filterpy) estimates
the rest from the poses.

The estimator's assumptions: each of the six axes [x y z phi theta psi] (NED m, rad) moves at a
nearly constant acceleration, driven by continuous white jerk of power spectral density
``JERK_PSD`` ((m/s^3)^2/Hz, (rad/s^3)^2/Hz), the same model at any stream rate (Bar-Shalom et
al. 2001, sec. 6.2.3, ``Q_continuous_white_noise``); a ground station's positions are exact to
``POSITION_SIGMA`` (m, rad). An operator's velocity is not fused: fed forward as given, it is
not also made to fight the poses, so a velocity field that disagrees with them does not turn
into an acceleration. The filter tracks a constant velocity and a constant acceleration without
lag (a type-3 loop). Measured at 10 Hz (``tests/test_follow.py``, docs/tracking.md):

* a heave of 0.3 m at 0.2 Hz: the acceleration lags by about a sample interval (0.11 s), the
  velocity is within 1 % of its amplitude;
* a 2 m circle at 0.3 m/s: the velocity within 0.1 mm/s (the constant-velocity filter this
  replaced lagged by 0.06 s there, 2.8 mm/s);
* the price of the acceleration: on poses with 1 mm of white noise, the filter's own
  assumption, the acceleration estimate carries 0.14 m/s^2 RMS of it (the smoothed difference
  of velocities it replaced carried 0.06).

Angles are unwrapped against the filter's own prediction, so a heading streamed through +-pi is
a continuous turn. A pose less than half the stream's interval (a running mean of its gaps)
after the last (a burst, or a clock that changed) is no evidence of an acceleration: it moves
the filter's pose and velocity, and its acceleration is kept as it was. That guards one pose;
the clock change that made such a pose in the bridge (its targets timed at the step until it
knows the vehicle's clock, then with their send time) is taken out before it reaches the
filter (``approach.ApproachController._one_clock``).

A stream that stops arriving (nothing for ``HOLD_AFTER`` intervals) gives velocity 0: the last
target is held. A pose after a longer gap than ``STREAM_GAP_S`` starts a new stream at rest.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

STREAM_GAP_S = 1.5      # s: a pose later than this after the last starts a new stream
HOLD_AFTER = 2.5        # sample intervals without a pose: the stream has stopped
JERK_PSD = 1.0          # (m/s^3)^2/Hz ((rad/s^3)^2/Hz): the target's unmodelled jerk; at
                        # 10 Hz its acceleration may change by about 0.3 m/s^2 a sample. At 0.5
                        # the campaign's fastest heave (0.3 m at 0.2 Hz) is followed 5 % less
                        # closely; at 2.0 the reference lurches 0.51 m/s^2 when a stream
                        # starts moving from rest (0.41 at 1.0, 0.30 at 0.5)
POSITION_SIGMA = 1e-3   # m (rad): the target's positions as a ground station sends them
ACCEL0_SIGMA = 0.05     # m/s^2 (rad/s^2): a new stream's acceleration, before its poses tell

_H = np.kron(np.eye(6), np.array([[1.0, 0.0, 0.0]]))   # the filter measures the poses


class TargetMotion:
    """The velocity and acceleration (6, each) of a stream of target poses (see the module
    docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """No stream: the next pose starts one, at rest."""
        self.kf: KalmanFilter | None = None
        self.t_last: float | None = None
        self.interval: float | None = None
        self.given: np.ndarray | None = None

    def arrive(self, t: float, pose: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """A new target ``pose`` (6,) at time t (s), with the operator's ``velocity`` (6,;
        m/s, rad/s; None: estimate it from the poses)."""
        pose = np.asarray(pose, float)
        gap = None if self.t_last is None else t - self.t_last
        if gap is None or gap > STREAM_GAP_S or gap <= 0.0:
            self._start(pose)
        else:
            self._update(pose, gap, off_rhythm=self.interval is not None
                         and gap < 0.5 * self.interval)
            self.interval = gap if self.interval is None else 0.7 * self.interval + 0.3 * gap
        self.given = None if velocity is None else np.asarray(velocity, float).copy()
        self.t_last = float(t)

    def shift(self, dt: float) -> None:
        """Move the stream's past by ``dt`` (s): its poses were timed on a clock that is
        ``dt`` off the one the next pose is timed on (the bridge's stamps change from the
        control instants to the sent times when the vehicle's clock is first known)."""
        if self.t_last is not None:
            self.t_last += float(dt)

    def acceleration(self, t: float) -> np.ndarray:
        """The target's acceleration at time t (6,): zero without a stream, at its first pose or
        once it stopped."""
        if self.interval is None or not np.any(self.velocity(t)):
            return np.zeros(6)
        return self.kf.x[2::3, 0].copy()

    def velocity(self, t: float) -> np.ndarray:
        """The target's velocity at time t (6,): zero without a stream or once it stopped."""
        if self.t_last is None or (self.interval is None and self.given is None):
            return np.zeros(6)
        hold = HOLD_AFTER * (self.interval if self.interval is not None else STREAM_GAP_S)
        if t - self.t_last > min(hold, STREAM_GAP_S):
            return np.zeros(6)
        if self.given is not None:
            return self.given.copy()
        return self.kf.x[1::3, 0].copy()

    # -- the filter ----------------------------------------------------------------------------
    def _start(self, pose: np.ndarray) -> None:
        kf = KalmanFilter(dim_x=18, dim_z=6)
        kf.x = np.zeros((18, 1))
        kf.x[0::3, 0] = pose
        kf.P = np.kron(np.eye(6), np.diag([POSITION_SIGMA ** 2, 1.0, ACCEL0_SIGMA ** 2]))
        kf.H = _H
        kf.R = POSITION_SIGMA ** 2 * np.eye(6)
        self.kf, self.interval = kf, None

    def _update(self, pose: np.ndarray, dt: float, off_rhythm: bool) -> None:
        kf = self.kf
        kf.F = np.kron(np.eye(6), np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt],
                                            [0.0, 0.0, 1.0]]))
        kf.Q = np.kron(np.eye(6), Q_continuous_white_noise(3, dt, JERK_PSD))
        kf.predict()
        z = pose.copy()
        pred = kf.x[0::3, 0]
        z[3:] += 2.0 * math.pi * np.round((pred[3:] - z[3:]) / (2.0 * math.pi))
        accel = kf.x[2::3, 0].copy()
        kf.update(z.reshape(6, 1))
        if off_rhythm:
            kf.x[2::3, 0] = accel
