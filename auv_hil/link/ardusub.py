"""The state in ArduSub's standard telemetry, both ways: ``ATTITUDE`` (#30: roll, pitch, yaw in
rad; body rates p, q, r in rad/s) and ``LOCAL_POSITION_NED`` (#32: position and velocity in NED,
m and m/s), both stamped with ``time_boot_ms``. The body velocity is nu_1 = R(Theta)^T v_NED
(Fossen eq. 2.18); the wire format itself (MANUAL_CONTROL, modes) is ``auv_hil.link.wire.ardusub``.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.link.wire import dialect as d
from auv_hil.link.wire.messages import State
from auv_hil.model.kinematics import Rzyx, Tzyx


def body_from_ned(euler: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """nu_1 = R(phi, theta, psi)^T v_NED (zyx Euler angles, rad)."""
    return Rzyx(*euler).T @ np.asarray(v_ned, float)


def telemetry(t_boot_ms: int, eta: np.ndarray, nu: np.ndarray) -> list:
    """ATTITUDE then LOCAL_POSITION_NED of (eta, nu), as ArduSub streams them."""
    v = Rzyx(*eta[3:6]) @ nu[:3]
    return [d.MAVLink_attitude_message(int(t_boot_ms), *(float(x) for x in eta[3:6]),
                                       *(float(x) for x in nu[3:6])),
            d.MAVLink_local_position_ned_message(int(t_boot_ms), *(float(x) for x in eta[:3]),
                                                 *(float(x) for x in v))]


class StateAssembler:
    """Pairs ATTITUDE with LOCAL_POSITION_NED into a :class:`State`.

    A state is emitted on each LOCAL_POSITION_NED, with the newest ATTITUDE no more than
    ``max_skew_ms`` apart (ArduSub streams the two at their own rates, and a link reorders
    them). Its time is the newer of the two stamps; the older half is carried forward to it
    with its own rates (position with v_NED, angles with T(Theta) omega), so a 20 ms old
    attitude does not act as 20 ms of unmodelled delay. ValueError for non-finite fields."""

    def __init__(self, max_skew_ms: int = 100) -> None:
        self.max_skew_ms = max_skew_ms
        self.att = None
        self.unpaired = 0
        self.skewed = 0        # states whose halves had different stamps

    def add(self, m) -> State | None:
        kind = m.get_type()
        if kind == "ATTITUDE":
            vals = [m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed]
            if not all(math.isfinite(v) for v in vals):
                raise ValueError("ATTITUDE has non-finite fields")
            self.att = m
            return None
        if kind != "LOCAL_POSITION_NED":
            return None
        vals = [m.x, m.y, m.z, m.vx, m.vy, m.vz]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("LOCAL_POSITION_NED has non-finite fields")
        a = self.att
        if a is None or abs(int(a.time_boot_ms) - int(m.time_boot_ms)) > self.max_skew_ms:
            self.unpaired += 1
            return None
        # bring the older half forward to the newer one's time (Fossen eq. 2.40 for the angles)
        skew = (int(a.time_boot_ms) - int(m.time_boot_ms)) / 1e3
        pos = np.array([m.x, m.y, m.z], float)
        v_ned = np.array([m.vx, m.vy, m.vz], float)
        euler = np.array([a.roll, a.pitch, a.yaw], float)
        rates = np.array([a.rollspeed, a.pitchspeed, a.yawspeed], float)
        if skew < 0:
            euler = euler + Tzyx(euler[0], euler[1]) @ rates * -skew
        elif skew > 0:
            pos = pos + v_ned * skew
        self.skewed += skew != 0
        t_ms = max(int(a.time_boot_ms), int(m.time_boot_ms))
        nu = np.concatenate((body_from_ned(euler, v_ned), rates))
        return State(t_ms * 1000, np.concatenate((pos, euler)), nu, 0)
