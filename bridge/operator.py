"""The operator's ground station: ``auv-hil bridge --gcs udp://HOST:PORT``.

Like the plant's ``--gcs``, the bridge sends to HOST:PORT -- its HEARTBEAT (1 Hz) and the target
in force as POSITION_TARGET_LOCAL_NED (1 Hz and whenever it changes) -- and it listens to whoever
answers on that socket, as QGroundControl and MAVProxy do on 14550. From there it takes
SET_POSITION_TARGET_LOCAL_NED:

* ``coordinate_frame`` MAV_FRAME_LOCAL_NED; ``target_system`` the vehicle's system id (not the
  broadcast 0); ``target_component`` 0 or the bridge's own;
* x, y, z (NED, m) and yaw (rad) per ``type_mask``: a field whose IGNORE bit is set keeps the
  value of the target in force; velocity, acceleration and yaw-rate fields are not used (this is
  a position controller); roll and pitch keep the target in force.

A target whose used fields are not finite, or that lies outside the :class:`Envelope` (the
site's: ``--operator-envelope``), is refused and counted by reason, and the target in force is
kept. Until an operator's target is accepted, the scenario's
schedule is the reference (repeatable runs); after it, the operator's. The controller plans the
approach to a new target from the pose it measures at that moment (``auv_hil.controllers
.approach``). The link is an :class:`~auv_hil.link.endpoint.Endpoint` with its own
:class:`~auv_hil.link.screen.FrameScreen`: signing, malformed-frame counting and the flood budget
are the command link's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.link.endpoint import Endpoint, EndpointSpec
from auv_hil.link.screen import FrameScreen, field_offset
from auv_hil.link.wire import dialect as d

TARGET_PERIOD_S = 1.0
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

    The default is a site, not a test: 100 m by 100 m around the scenario's origin, from its
    z = 0 (for ArduSub the EKF origin, the surface) down to 50 m -- half the BlueROV2's rated
    100 m --, and any heading: the controllers turn the short way across +-pi. A site sets its
    own with ``--operator-envelope`` (:meth:`from_values`).
    """

    x: float = 50.0
    y: float = 50.0
    z_min: float = 0.0
    z_max: float = 50.0
    yaw: float = math.pi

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
        * ``XY,ZMAX``: also 0 <= z <= ZMAX m (the depth below the scenario's z = 0);
        * ``X,Y,Z,YAW``: |x| <= X, |y| <= Y, |z| <= Z (m), |yaw| <= YAW (rad): a box around
          the scenario's origin (the form before the default was a site's).
        """
        v = [float(x) for x in v]
        if len(v) == 1:
            return cls(x=v[0], y=v[0])
        if len(v) == 2:
            return cls(x=v[0], y=v[0], z_max=v[1])
        if len(v) == 4:
            return cls(x=v[0], y=v[1], z_min=-v[2], z_max=v[2], yaw=v[3])
        raise ConfigError(f"operator envelope is 1, 2 or 4 numbers (XY, XY,ZMAX or X,Y,Z,YAW), "
                          f"got {v}")

    def contains(self, x: float, y: float, z: float, yaw: float) -> bool:
        return (abs(x) <= self.x and abs(y) <= self.y and self.z_min <= z <= self.z_max
                and abs(yaw) <= self.yaw)

    def __str__(self) -> str:
        return (f"|x| <= {self.x:g}, |y| <= {self.y:g}, {self.z_min:g} <= z <= {self.z_max:g} m, "
                f"|yaw| <= {self.yaw:.4g} rad")


class TargetRefused(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED the bridge does not take; ``reason`` is its counter."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


def target_from(m, current: np.ndarray, vehicle: int, component: int,
                envelope: Envelope) -> np.ndarray:
    """The new eta target (6,) a SET_POSITION_TARGET_LOCAL_NED sets over ``current`` (the target
    in force), or :class:`TargetRefused` with the reason."""
    if m.target_system != vehicle:
        raise TargetRefused("wrong_target", f"target_system {m.target_system}, the vehicle is "
                            f"{vehicle}")
    if m.target_component not in (0, component):
        raise TargetRefused("wrong_component", f"target_component {m.target_component}, not 0 "
                            f"or {component}")
    if m.coordinate_frame != d.MAV_FRAME_LOCAL_NED:
        raise TargetRefused("frame", f"coordinate_frame {m.coordinate_frame}, only "
                            f"MAV_FRAME_LOCAL_NED ({d.MAV_FRAME_LOCAL_NED}) is taken")
    used = [(name, i) for name, bit, i in _FIELDS if not m.type_mask & bit]
    if not used:
        raise TargetRefused("nothing_to_set", f"type_mask {m.type_mask:#06x} ignores x, y, z "
                            "and yaw (velocity and acceleration targets are not taken)")
    out = np.array(current, float)
    for name, i in used:
        v = float(getattr(m, name))
        if not math.isfinite(v):
            raise TargetRefused("non_finite", f"{name} = {v}")
        out[i] = v
    if not envelope.contains(*out[[0, 1, 2, 5]]):
        raise TargetRefused("out_of_envelope", f"x y z yaw = {np.round(out[[0, 1, 2, 5]], 3)} "
                            f"outside the envelope {envelope}")
    return out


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
        self.vehicle, self.compid = spec.topic_sysid, spec.compid
        self.envelope = envelope if envelope is not None else Envelope()
        self.target: np.ndarray | None = None      # None: the scenario's schedule
        self.stats = OperatorStats()
        self._reported: np.ndarray | None = None
        self._last_report = -1e9

    def reference(self, scheduled: np.ndarray) -> np.ndarray:
        """The target in force: the operator's, or (none accepted yet) the schedule's."""
        return scheduled if self.target is None else self.target

    def poll(self, scheduled: np.ndarray) -> None:
        """Take what the ground station sent (never waits); ``scheduled`` is the schedule's
        reference now, over which a first operator's target is laid."""
        for m in self.endpoint.receive(0.0):
            if m.get_type() == "HEARTBEAT":
                self.stats.gcs_heartbeats += 1
            elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.offer(m, scheduled)

    def offer(self, m, scheduled: np.ndarray) -> bool:
        """Take one SET_POSITION_TARGET_LOCAL_NED, or refuse and count it; True if taken."""
        try:
            self.target = target_from(m, self.reference(scheduled), self.vehicle, self.compid,
                                      self.envelope)
        except TargetRefused as exc:
            stats = self.stats
            stats.targets_refused += 1
            stats.refused_by_reason[exc.reason] = stats.refused_by_reason.get(exc.reason, 0) + 1
            self.endpoint.warn.warn(f"target-{exc.reason}", f"bridge: operator target refused "
                              f"({exc.reason}): {exc}; the target in force is kept")
            return False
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
