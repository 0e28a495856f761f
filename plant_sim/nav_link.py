"""The companion computer's navigation drivers, for the ardupilot-json plant: the DVL and the
dock fix (``auv_hil.sim.nav_sensors``) sent to the firmware over MAVLink, as a BlueROV2's
BlueOS extensions send them through mavlink-router:

* VISION_POSITION_DELTA (#11011, ardupilotmega) per DVL reading: ``time_usec`` the firmware's
  time, ``time_delta_usec`` the interval, ``position_delta`` the body-frame displacement (m),
  ``angle_delta`` the attitude change (rad), ``confidence`` 100 (%);
* VISION_POSITION_ESTIMATE (#102) per fix: NED position (m) relative to the local origin,
  the attitude (zyx Euler rad); covariance unknown (NaN first: the firmware then
  takes its VISO_POS_M_NSE / VISO_YAW_M_NSE);
* SET_GPS_GLOBAL_ORIGIN (#48) once a second of firmware time: without a GPS the estimator's
  origin comes from the companion, as the DVL driver sets it.

The messages are encoded with pymavlink's stock ``ardupilotmega`` dialect (the companion's
dialect; VISION_POSITION_DELTA is not in ``common``) as system ``sysid``, component 197
(MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np

from auv_hil.link.transport.udp import UdpSender
from auv_hil.model.navigation import Navigation
from auv_hil.sim.nav_sensors import DvlSensor, FixSensor

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as apm  # noqa: E402

COMPID = 197                # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
ORIGIN_PERIOD_S = 1.0       # firmware s between SET_GPS_GLOBAL_ORIGIN


class _Out:
    """A file-like sink for pymavlink's encoder (it writes each packed frame)."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(bytes(data))


class NavLink:
    """Sends the DVL and the fix to ``url`` (udp://) each time they are due (module docstring).
    ``origin`` (NED m) is the scenario-frame point the firmware's local frame starts at;
    ``home`` (lat deg, lon deg, alt m) the EKF origin it is told."""

    def __init__(self, url: str, nav: Navigation, seed: int, origin, home: tuple[float, ...],
                 sysid: int = 1, target_system: int = 1) -> None:
        self.out = _Out()
        self.mav = apm.MAVLink(self.out, srcSystem=sysid, srcComponent=COMPID)
        self.sender = UdpSender(url)
        self.dvl = DvlSensor(nav.dvl, seed)
        self.fix = FixSensor(nav.fix, seed, origin)
        self.home, self.target = home, target_system
        self._origin_next: float | None = None
        self.counts = {"dvl_msgs": 0, "fix_msgs": 0, "origin_msgs": 0}

    def tick(self, t: float, state: Callable[[], np.ndarray]) -> None:
        """At firmware time t (s): send what is due, of the true state ``state()`` (called
        only then: it costs an attitude conversion)."""
        us = round(t * 1e6)
        if self._origin_next is None or t >= self._origin_next or t < self._origin_next - 2:
            self._origin_next = t + ORIGIN_PERIOD_S
            lat, lon, alt = self.home
            self.mav.send(self.mav.set_gps_global_origin_encode(
                self.target, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), us))
            self.counts["origin_msgs"] += 1
        dvl, fix = self.dvl.due(t), self.fix.due(t)
        x = state() if dvl or fix else None
        if dvl and (r := self.dvl.read(t, x)) is not None:
            dt, _, dpos, dang = r
            self.mav.send(self.mav.vision_position_delta_encode(
                us, round(dt * 1e6), [float(v) for v in dang], [float(v) for v in dpos], 100.0))
            self.counts["dvl_msgs"] += 1
        if fix:
            pos, euler = self.fix.read(x)
            cov = [math.nan] + [0.0] * 20
            self.mav.send(self.mav.vision_position_estimate_encode(
                us, *(float(v) for v in pos), *(float(v) for v in euler), cov))
            self.counts["fix_msgs"] += 1
        for frame in self.out.frames:
            self.sender.send(frame)
        self.out.frames.clear()

    def next_due(self) -> float | None:
        """The firmware time (s) something is next due at (a DVL reading, a fix, the origin),
        or None before the first :meth:`tick`: a loop that steps frames without calling
        :meth:`tick` must stop before it."""
        due = (self.dvl.clock.next_t, self.fix.clock.next_t, self._origin_next)
        return None if any(d is None for d in due) else min(due)

    def close(self) -> None:
        self.sender.close()
