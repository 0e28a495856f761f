"""The operator's ground station: ``auv-hil bridge --gcs udp://HOST:PORT``.

Like the plant's ``--gcs``, the bridge sends to HOST:PORT -- its HEARTBEAT (1 Hz) and the target
in force as POSITION_TARGET_LOCAL_NED (1 Hz and whenever it changes) -- and it listens to whoever
answers on that socket, as QGroundControl and MAVProxy do on 14550. From there it takes
SET_POSITION_TARGET_LOCAL_NED:

* ``target_system`` the vehicle's system id (not the broadcast 0); ``target_component`` 0 or
  the bridge's own;
* x, y, z (m) and yaw (rad) per ``type_mask``: a field whose IGNORE bit is set keeps the value
  of the target in force; roll and pitch keep the target in force;
* ``coordinate_frame``, converted with the vehicle's pose when the target arrives (the last
  state the bridge received), as ArduPilot reads them:

  - MAV_FRAME_LOCAL_NED (1): x, y, z in the local NED frame, yaw absolute;
  - MAV_FRAME_LOCAL_OFFSET_NED (7): x, y, z an offset from the vehicle's position along the
    NED axes, yaw absolute;
  - MAV_FRAME_BODY_NED (8) and MAV_FRAME_BODY_OFFSET_NED (9): x, y, z an offset from the
    vehicle's position along its heading (x forward, y right, z down), yaw relative to its
    heading;
* vx, vy, vz (m/s) and yaw_rate (rad/s), when ``type_mask`` uses them: the target's velocity,
  fed forward to the controller (``ApproachController.target_velocity``; NED axes, rotated by
  the heading in the body frames); without them the controller estimates it from the stream.
  Acceleration fields are not used.

A target is refused, counted by reason and the target in force kept when its used fields are
not finite (``non_finite``), it lies outside the :class:`Envelope` (the site's:
``--operator-envelope``; a jump of a kilometre is outside it: ``out_of_envelope``), its frame
is another (``frame``), it comes from a second ground station while the first is alive
(``second_operator``: the first station that sends an accepted target owns the vehicle until
it is silent for ``OWNER_TIMEOUT_S``), or it comes faster than ``MAX_RATE_HZ`` from the owner
(``rate_limited``: a token bucket of ``BURST``; a flood costs one decode per message and never
a re-plan). Until an
operator's target is accepted, the scenario's schedule is the reference (repeatable runs);
after it, the operator's. The controller follows a stream of targets from its planned state
(``auv_hil.controllers.approach``). The link is an :class:`~auv_hil.link.endpoint.Endpoint`
with its own :class:`~auv_hil.link.screen.FrameScreen`: signing, malformed-frame counting and
the flood budget are the command link's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.link.endpoint import Endpoint, EndpointSpec
from auv_hil.link.screen import FrameScreen, field_offset
from auv_hil.link.wire import dialect as d
from bridge.station_clock import MAX_AGE_S, StationClock

TARGET_PERIOD_S = 1.0
MAX_RATE_HZ = 100.0       # targets per second taken from the owner; more are rate-limited
BURST = 10                # targets the owner may send at once (a token bucket of this depth)
OWNER_TIMEOUT_S = 5.0     # s without a message from the owning station: another may take over
FRAMES = {d.MAV_FRAME_LOCAL_NED: "local", d.MAV_FRAME_LOCAL_OFFSET_NED: "local_offset",
          d.MAV_FRAME_BODY_NED: "body", d.MAV_FRAME_BODY_OFFSET_NED: "body"}
_VEL = (("vx", d.POSITION_TARGET_TYPEMASK_VX_IGNORE, 0),
        ("vy", d.POSITION_TARGET_TYPEMASK_VY_IGNORE, 1),
        ("vz", d.POSITION_TARGET_TYPEMASK_VZ_IGNORE, 2),
        ("yaw_rate", d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, 5))
# the fields we read, with the type_mask bit that says "ignore it" and the index in eta
_FIELDS = (("x", d.POSITION_TARGET_TYPEMASK_X_IGNORE, 0),
           ("y", d.POSITION_TARGET_TYPEMASK_Y_IGNORE, 1),
           ("z", d.POSITION_TARGET_TYPEMASK_Z_IGNORE, 2),
           ("yaw", d.POSITION_TARGET_TYPEMASK_YAW_IGNORE, 5))
# what we report: position and yaw; velocity, acceleration and yaw rate not set
_REPORT_MASK = (d.POSITION_TARGET_TYPEMASK_VX_IGNORE | d.POSITION_TARGET_TYPEMASK_VY_IGNORE
                | d.POSITION_TARGET_TYPEMASK_VZ_IGNORE | d.POSITION_TARGET_TYPEMASK_AX_IGNORE
                | d.POSITION_TARGET_TYPEMASK_AY_IGNORE | d.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


@dataclass(frozen=True)
class Envelope:
    """Where an operator's target may lie, in the scenario's NED frame (m, rad):
    ``|x| <= x``, ``|y| <= y``, ``z_min <= z <= z_max`` and ``|yaw| <= yaw``.

    The default is a site, not a test: 100 m by 100 m around the scenario's origin, from the
    sea surface down to 50 m -- half the BlueROV2's rated 100 m --, and any heading: the
    controllers turn the short way across +-pi. A site sets its own with
    ``--operator-envelope`` (:meth:`from_values`). With ``depth`` the z bounds are depths below
    the sea surface, and :meth:`in_frame` puts them in a scenario's frame, whose origin may lie
    below the surface (``Scenario.origin_depth``: the Naminow-D scenarios' is 10 m down, and a
    target 3 cm above that origin is 9.97 m deep, not out of the site).
    """

    x: float = 50.0
    y: float = 50.0
    z_min: float = 0.0
    z_max: float = 50.0
    yaw: float = math.pi
    depth: bool = True

    def __post_init__(self) -> None:
        finite = all(math.isfinite(v) for v in (self.x, self.y, self.z_min, self.z_max, self.yaw))
        if not (finite and self.x > 0 and self.y > 0 and self.yaw > 0
                and self.z_min < self.z_max):
            raise ConfigError(f"operator envelope needs finite bounds, |x|, |y| and |yaw| > 0 and "
                              f"z_min < z_max; got x {self.x:g}, y {self.y:g}, z from "
                              f"{self.z_min:g} to {self.z_max:g}, yaw {self.yaw:g}")

    @classmethod
    def from_values(cls, v: Sequence[float]) -> Envelope:
        """The envelope ``--operator-envelope`` writes as 1, 2 or 4 numbers:

        * ``XY``: |x|, |y| <= XY m; depth and heading as the default's;
        * ``XY,ZMAX``: also from the sea surface down to ZMAX m;
        * ``X,Y,Z,YAW``: |x| <= X, |y| <= Y, |z| <= Z (m), |yaw| <= YAW (rad): a box around
          the scenario's origin, in its frame (the form before the default was a site's).
        """
        v = [float(x) for x in v]
        if len(v) == 1:
            return cls(x=v[0], y=v[0])
        if len(v) == 2:
            return cls(x=v[0], y=v[0], z_max=v[1])
        if len(v) == 4:
            return cls(x=v[0], y=v[1], z_min=-v[2], z_max=v[2], yaw=v[3], depth=False)
        raise ConfigError(f"operator envelope is 1, 2 or 4 numbers (XY, XY,ZMAX or X,Y,Z,YAW), "
                          f"got {v}")

    def in_frame(self, surface_z: float) -> Envelope:
        """The envelope in a scenario's NED frame whose sea surface is at z = ``surface_z`` (m,
        ``Scenario.surface_z``): depths become z = surface_z + depth. A box in the frame
        already (``depth`` False) is itself."""
        if not self.depth:
            return self
        return replace(self, z_min=self.z_min + surface_z, z_max=self.z_max + surface_z,
                       depth=False)

    def contains(self, x: float, y: float, z: float, yaw: float) -> bool:
        return (abs(x) <= self.x and abs(y) <= self.y and self.z_min <= z <= self.z_max
                and abs(yaw) <= self.yaw)

    def __str__(self) -> str:
        z = (f"{self.z_min:g} to {self.z_max:g} m deep" if self.depth
             else f"{self.z_min:g} <= z <= {self.z_max:g} m")
        return f"|x| <= {self.x:g}, |y| <= {self.y:g}, {z}, |yaw| <= {self.yaw:.4g} rad"


class TargetRefused(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED the bridge does not take; ``reason`` is its counter."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


def target_from(m, current: np.ndarray, vehicle: int, component: int, envelope: Envelope,
                pose: np.ndarray | None = None) -> np.ndarray:
    """The new eta target (6,) a SET_POSITION_TARGET_LOCAL_NED sets over ``current`` (the target
    in force), its offsets taken from the vehicle's ``pose`` (6,; NED m, rad; default: the
    target in force), or :class:`TargetRefused` with the reason."""
    return target_and_velocity(m, current, vehicle, component, envelope, pose)[0]


def target_and_velocity(m, current: np.ndarray, vehicle: int, component: int,
                        envelope: Envelope, pose: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray | None]:
    """(the target (6,), its velocity (6,; m/s, rad/s) or None when the message has none) of a
    SET_POSITION_TARGET_LOCAL_NED (see the module docstring), or :class:`TargetRefused`."""
    if m.target_system != vehicle:
        raise TargetRefused("wrong_target", f"target_system {m.target_system}, the vehicle is "
                            f"{vehicle}")
    if m.target_component not in (0, component):
        raise TargetRefused("wrong_component", f"target_component {m.target_component}, not 0 "
                            f"or {component}")
    frame = FRAMES.get(m.coordinate_frame)
    if frame is None:
        raise TargetRefused("frame", f"coordinate_frame {m.coordinate_frame}: taken are "
                            "MAV_FRAME_LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and "
                            "BODY_OFFSET_NED (1, 7, 8, 9)")
    used = [(name, i) for name, bit, i in _FIELDS if not m.type_mask & bit]
    vel_used = [(name, i) for name, bit, i in _VEL if not m.type_mask & bit]
    if not used:
        raise TargetRefused("nothing_to_set", f"type_mask {m.type_mask:#06x} ignores x, y, z "
                            "and yaw (a velocity alone is no target)")
    for name, _ in used + vel_used:
        v = float(getattr(m, name))
        if not math.isfinite(v):
            raise TargetRefused("non_finite", f"{name} = {v}")
    here = np.array(current if pose is None else pose, float)
    psi = float(here[5])
    c, s = math.cos(psi), math.sin(psi)
    out = np.array(current, float)
    given = {name: float(getattr(m, name)) for name, _ in used}
    if frame == "local":
        for name, i in used:
            out[i] = given[name]
    else:
        off = np.array([given.get(k, 0.0) for k in ("x", "y", "z")])
        if frame == "body":                     # along the heading: x forward, y right
            off[:2] = c * off[0] - s * off[1], s * off[0] + c * off[1]
        for _name, i in used:
            if i < 3:
                out[i] = here[i] + off[i]
        if "yaw" in given:
            out[5] = math.remainder(given["yaw"] + (psi if frame == "body" else 0.0),
                                    2 * math.pi)
    if not envelope.contains(*out[[0, 1, 2, 5]]):
        raise TargetRefused("out_of_envelope", f"x y z yaw = {np.round(out[[0, 1, 2, 5]], 3)} "
                            f"outside the envelope {envelope}")
    if not vel_used:
        return out, None
    vel = np.zeros(6)
    for name, i in vel_used:
        vel[i] = float(getattr(m, name))
    if frame == "body":
        vel[0], vel[1] = c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]
    return out, vel


@dataclass
class OperatorStats:
    targets_accepted: int = 0
    targets_refused: int = 0
    refused_by_reason: dict[str, int] = field(default_factory=dict)
    gcs_heartbeats: int = 0
    targets_reported: int = 0


class Operator:
    """The ground-station link of the bridge and the operator's target (see the module).

    ``spec`` is the link's: the station's URL, the bridge's identity (``sysid``, ``compid``),
    the vehicle's system id (``topic_sysid``, the ``target_system`` a target must name) and the
    signing; its ``name`` is "operator" in the log lines."""

    def __init__(self, spec: EndpointSpec, envelope: Envelope | None = None) -> None:
        cls = d.MAVLink_set_position_target_local_ned_message
        screen = FrameScreen((d.MAVLINK_MSG_ID_HEARTBEAT,
                              d.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED),
                             targets={d.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                                      field_offset(cls, "target_system")},
                             our_ids=(spec.topic_sysid,))
        self.endpoint = Endpoint(spec, screen)
        self.endpoint.transport.stamp_arrivals()   # a target's arrival, not its poll
        self.vehicle, self.compid = spec.topic_sysid, spec.compid
        self.envelope = envelope if envelope is not None else Envelope()
        self.target: np.ndarray | None = None      # None: the scenario's schedule
        self.velocity: np.ndarray | None = None    # the target's, when the station gives it
        self.target_time: float | None = None      # vehicle time (s) the target was sent
        self.station_clock = StationClock()
        self.pose: np.ndarray | None = None        # the vehicle's, for offsets (set by the bridge)
        self.owner: tuple[int, int] | None = None  # (sysid, compid) of the station in control
        self._owner_seen = -math.inf
        self._tokens, self._refill = float(BURST), -math.inf
        self.stats = OperatorStats()
        self._reported: np.ndarray | None = None
        self._last_report = -1e9

    def reference(self, scheduled: np.ndarray) -> np.ndarray:
        """The target in force: the operator's, or (none accepted yet) the schedule's."""
        return scheduled if self.target is None else self.target

    def poll(self, scheduled: np.ndarray, vehicle_time: float | None = None,
             realtime: bool = True) -> None:
        """Take what the ground station sent (never waits); ``scheduled`` is the schedule's
        reference now, over which a first operator's target is laid; ``vehicle_time`` (s) the
        vehicle's clock now. A target taken is stamped when it was sent (``station_clock``),
        from when it arrived: the kernel's stamp where the transport has one, so that a target
        that waited in the socket for the bridge's loop is not taken as sent later (the
        follower extrapolates a moving target from that time); else the poll's time.
        ``realtime`` False (lockstep: ``vehicle_time`` is the simulation's, which a wall-clock
        age does not measure): the poll's time."""
        wall = time.time()
        for m in self.endpoint.receive(0.0):
            if m.get_type() == "HEARTBEAT":
                self.stats.gcs_heartbeats += 1
                if (m.get_srcSystem(), m.get_srcComponent()) == self.owner:
                    self._owner_seen = time.monotonic()
            elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                if self.offer(m, scheduled):
                    received = vehicle_time
                    arrived = getattr(m, "arrived", None)
                    stamped = realtime and received is not None and arrived is not None
                    if stamped:
                        received -= min(max(wall - arrived, 0.0), MAX_AGE_S)
                    self.target_time = self.station_clock.sent_at(m.time_boot_ms, received,
                                                                  stamped)

    def offer(self, m, scheduled: np.ndarray, now: float | None = None) -> bool:
        """Take one SET_POSITION_TARGET_LOCAL_NED, or refuse and count it; True if taken.
        ``now``: the wall clock (s, monotonic; default: now), for the rate limit and the
        owner's timeout."""
        now = time.monotonic() if now is None else now
        src = (m.get_srcSystem(), m.get_srcComponent())
        try:
            if (self.owner is not None and src != self.owner
                    and now - self._owner_seen < OWNER_TIMEOUT_S):
                raise TargetRefused("second_operator", f"station {src[0]}/{src[1]} while "
                                    f"{self.owner[0]}/{self.owner[1]} is in control")
            if src == self.owner:
                self._owner_seen = now
            if src == self.owner:
                self._tokens = min(BURST, self._tokens + (now - self._refill) * MAX_RATE_HZ)
                self._refill = now
                if self._tokens < 1.0:
                    raise TargetRefused("rate_limited", f"more than {MAX_RATE_HZ:g} targets/s")
            target, vel = target_and_velocity(m, self.reference(scheduled), self.vehicle,
                                              self.compid, self.envelope, self.pose)
        except TargetRefused as exc:
            stats = self.stats
            stats.targets_refused += 1
            stats.refused_by_reason[exc.reason] = stats.refused_by_reason.get(exc.reason, 0) + 1
            self.endpoint.warn.warn(f"target-{exc.reason}", f"bridge: operator target refused "
                              f"({exc.reason}): {exc}; the target in force is kept")
            return False
        self.target, self.velocity = target, vel
        if src != self.owner:
            self._tokens, self._refill = float(BURST), now
        self._tokens -= 1.0
        self.owner, self._owner_seen = src, now
        self.stats.targets_accepted += 1
        return True

    def publish(self, heartbeat, t_boot_ms: int, target: np.ndarray) -> None:
        """Our HEARTBEAT (1 Hz) and the target in force (1 Hz and on change) to the station."""
        self.endpoint.heartbeat(heartbeat)
        now = time.monotonic()
        changed = self._reported is None or not np.array_equal(target, self._reported)
        if changed or now - self._last_report >= TARGET_PERIOD_S:
            self.endpoint.send(d.MAVLink_position_target_local_ned_message(
                int(t_boot_ms) & 0xFFFFFFFF, d.MAV_FRAME_LOCAL_NED, _REPORT_MASK,
                float(target[0]), float(target[1]), float(target[2]), 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, float(target[5]), 0.0))
            self._reported = np.array(target, float)
            self._last_report = now
            self.stats.targets_reported += 1

    def counters(self) -> dict:
        s = self.stats
        return {"operator_targets_accepted": s.targets_accepted,
                "operator_targets_refused": s.targets_refused,
                "operator_refused_by_reason": dict(s.refused_by_reason),
                "operator_target": None if self.target is None else self.target.tolist(),
                "operator_heartbeats": s.gcs_heartbeats,
                "operator_targets_reported": s.targets_reported,
                "operator_frames_malformed": self.endpoint.malformed,
                "operator_frames_wrong_target": self.endpoint.wrong_target,
                "operator_refused_signature": self.endpoint.bad_signature}

    def close(self) -> None:
        self.endpoint.close()
