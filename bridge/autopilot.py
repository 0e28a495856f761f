"""What the bridge speaks to: the auv-hil plant (ODOMETRY in, AUV_WRENCH out) or an ArduSub
flight controller (ATTITUDE + LOCAL_POSITION_NED in, MANUAL_CONTROL out, as a GCS).

Both give :class:`auv_hil.link.wire.messages.State` from incoming messages and a MAVLink message
for a
wrench; the ArduSub side also returns the wrench the vehicle will actually apply (clipped and
quantised), so the controller's tau_{k-1} is what was applied (a velocity-form MPC builds each
increment on it: feeding back the clipped value is its anti-windup).
"""

from __future__ import annotations

import logging

import numpy as np

from auv_hil.link import ardusub as ardusub_state
from auv_hil.link.records import RateLimitedLog
from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.messages import State

log = logging.getLogger("auv_hil.bridge")
AUTOPILOTS = ("auv-hil", "ardusub")


class NativeLink:
    """The auv-hil plant: ODOMETRY / AUV_WRENCH, as an onboard controller."""

    sysid, compid, mav_type = 254, d.MAV_COMP_ID_ONBOARD_COMPUTER, d.MAV_TYPE_ONBOARD_CONTROLLER
    name = "auv-hil"
    state_ids = (d.MAVLINK_MSG_ID_ODOMETRY,)

    def __init__(self, target_system: int, target_component: int) -> None:
        self.target_system, self.target_component = target_system, target_component

    def heartbeat(self):
        return msg.heartbeat(self.mav_type)

    def state(self, m) -> State | None:
        """A State from an incoming message (None if it is not a state); ValueError if bad."""
        return msg.read_odometry(m) if m.get_type() == "ODOMETRY" else None

    def command(self, st: State, frame: int, tau: np.ndarray, flags: int):
        """(message, wrench the vehicle applies)."""
        return (msg.wrench(st.t_usec, frame, tau, flags, self.target_system,
                           self.target_component), tau)

    def counters(self) -> dict:
        return {}


class ArduSubLink:
    """An ArduSub vehicle: we are a GCS (sysid 255) sending MANUAL_CONTROL with six axes."""

    sysid, compid, mav_type = 255, d.MAV_COMP_ID_MISSIONPLANNER, d.MAV_TYPE_GCS
    name = "ardusub"
    state_ids = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED)

    def __init__(self, target_system: int, manual_max: tuple[float, ...]) -> None:
        self.target_system = target_system
        self.w_max = np.asarray(manual_max, float)
        self.assembler = ardusub_state.StateAssembler()
        self.warn = RateLimitedLog()
        self.saturated_cmds = 0
        self.saturated_by_axis = dict.fromkeys(ardusub.AXES, 0)
        self.vehicle_heartbeats = 0
        self.vehicle_not_manual = 0

    def heartbeat(self):
        return d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                           d.MAV_STATE_ACTIVE, 3)

    def state(self, m) -> State | None:
        if m.get_type() == "HEARTBEAT":
            self._vehicle_heartbeat(m)
            return None
        return self.assembler.add(m)

    def _vehicle_heartbeat(self, m) -> None:
        if m.type == d.MAV_TYPE_GCS:
            return
        self.vehicle_heartbeats += 1
        armed = bool(m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
        if not armed or m.custom_mode != ardusub.ARDUSUB_MODE_MANUAL:
            self.vehicle_not_manual += 1
            self.warn.warn("mode", f"bridge: ArduSub is {'armed' if armed else 'DISARMED'} in "
                           f"mode {m.custom_mode} (MANUAL is {ardusub.ARDUSUB_MODE_MANUAL}): "
                           "MANUAL_CONTROL reaches the thrusters only when armed in MANUAL")

    def command(self, st: State, frame: int, tau: np.ndarray, flags: int):
        axes, clipped = ardusub.wrench_to_manual(tau, self.w_max)
        if clipped.any():
            self.saturated_cmds += 1
            names = [a for a, c in zip(ardusub.AXES, clipped, strict=True) if c]
            for a in names:
                self.saturated_by_axis[a] += 1
            self.warn.warn("saturated", f"bridge: wrench {np.round(tau, 1).tolist()} saturates "
                           f"MANUAL_CONTROL on {''.join(names)} (max {self.w_max.tolist()})")
        m = ardusub.manual_control(self.target_system, axes)
        return m, ardusub.manual_to_wrench(m, self.w_max)

    def counters(self) -> dict:
        return {"saturated_cmds": self.saturated_cmds,
                "saturated_by_axis": dict(self.saturated_by_axis),
                "states_unpaired": self.assembler.unpaired,
                "states_skewed": self.assembler.skewed,
                "vehicle_heartbeats": self.vehicle_heartbeats,
                "vehicle_not_manual": self.vehicle_not_manual}
