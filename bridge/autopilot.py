"""What the bridge speaks to: the auv-hil plant (ODOMETRY in, AUV_WRENCH out) or an ArduSub
flight controller (ATTITUDE + LOCAL_POSITION_NED in, MANUAL_CONTROL out, as a GCS).

Both give :class:`auv_hil.link.wire.messages.State` from incoming messages and a MAVLink message
for a
wrench; the ArduSub side also returns the wrench the vehicle will actually apply (clipped and
quantised), so the controller's tau_{k-1} is what was applied (a velocity-form MPC builds each
increment on it: feeding back the clipped value is its anti-windup).

Against ArduSub's firmware the ArduSub side also runs :class:`bridge.ardusub_session.
ArduSubSession` (stream rates, parameters, mode, arming, disarm on exit, why it waits) and, when
the vehicle reports its joystick gain and the vehicle file has thrusters, maps the wrench through
ArduSub's mixer and the thrust curve (``auv_hil.link.ardusub_mixer``) instead of the linear
``manual_max_wrench`` scale (which ``--manual-max-wrench`` still forces). Its states are stamped
from the first one it commands on (the scenario's clock starts there, as the ardupilot-json
plant's starts at the first thrust), positions shifted by ``origin`` (LOCAL_POSITION_NED is
relative to the EKF origin, where the vehicle's estimator started).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from auv_hil.link import ardusub as ardusub_state
from auv_hil.link.ardusub_mixer import ThrusterScale, manual_to_pwm
from auv_hil.link.records import RateLimitedLog
from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.messages import State
from auv_hil.model.thrusters import Thrusters
from bridge.ardusub_session import ArduSubSession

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

    def outgoing(self) -> list:
        return []

    def closing(self) -> list:
        return []

    def delay(self, st: State) -> float | None:
        return None


@dataclass(frozen=True, kw_only=True)
class ArduSubOptions:
    """How the bridge commands an ArduSub vehicle (``BridgeConfig.ardusub_options``)."""

    target_system: int
    manual_max: tuple[float, ...]       # N, N m: the linear MANUAL_CONTROL scale, full deflection
    manual_max_given: bool = False      # the user gave it: never the thrusters' scale instead
    arm: bool = True                    # set MANUAL and arm once it has a position
    origin: tuple[float, ...] = (0.0, 0.0, 0.0)   # scenario-frame NED of the EKF origin (m)
    firmware_delay_s: float = 0.012     # MANUAL_CONTROL -> thrusters, vehicle time
    guided: bool = False                # fly in GUIDED: send the target, not the sticks


class ArduSubLink:
    """An ArduSub vehicle: we are a GCS (sysid 255) sending MANUAL_CONTROL with six axes."""

    sysid, compid, mav_type = 255, d.MAV_COMP_ID_MISSIONPLANNER, d.MAV_TYPE_GCS
    name = "ardusub"
    state_ids = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                 d.MAVLINK_MSG_ID_COMMAND_ACK, d.MAVLINK_MSG_ID_PARAM_VALUE,
                 d.MAVLINK_MSG_ID_STATUSTEXT, d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)

    def __init__(self, options: ArduSubOptions, thrusters: Thrusters | None = None) -> None:
        self.target_system = options.target_system
        self.w_max = np.asarray(options.manual_max, float)
        self.thrusters, self.manual_max_given = thrusters, options.manual_max_given
        self.origin = np.asarray(options.origin, float)
        self.guided = options.guided
        self.mode = ardusub.ARDUSUB_MODE_GUIDED if self.guided else ardusub.ARDUSUB_MODE_MANUAL
        self.session = ArduSubSession(options.target_system, self.sysid, arm=options.arm,
                                      fw_latency_s=options.firmware_delay_s, mode=self.mode)
        self.scale: ThrusterScale | None = None
        self._scale_chosen = False
        self._waiting: str | None = "starting"
        self.t0_us: int | None = None       # vehicle time of the first state commanded on
        self.t0_last_us: int | None = None  # the last t0, also once commanding has stopped
        self._arrival = 0.0                  # wall time the newest state arrived
        self._turnaround = 0.0               # EWMA of state arrival -> command (wall s)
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
        """A state while the vehicle may be commanded (armed in its mode, ready), else None;
        every message also goes to the session."""
        self.session.on_message(m)
        if m.get_type() == "HEARTBEAT":
            self._vehicle_heartbeat(m)
            return None
        state = self.assembler.add(m)
        if state is None or not self.ready():
            return None
        if self.t0_us is None or state.t_usec < self.t0_us:
            self.t0_us = state.t_usec
            self.t0_last_us = self.t0_us    # kept for the report when commanding stops
        self._arrival = time.monotonic()
        eta = state.eta.copy()
        eta[:3] += self.origin
        return State(state.t_usec - self.t0_us, eta, state.nu, state.reset_counter)

    def ready(self) -> bool:
        """Whether to command now; says why not when that changes (and every few seconds)."""
        why = self.session.waiting_for()
        if why is None:
            if not self._scale_chosen:
                self._choose_scale()
            if self._waiting is not None:
                log.warning("bridge: commanding system %d (armed in %s)",
                            self.target_system, "GUIDED" if self.guided else "MANUAL")
        else:
            self.t0_us = None               # a new run (and a controller reset) when it resumes
            if why != self._waiting:
                log.warning("bridge: not commanding: %s", why)
            else:
                self.warn.warn("waiting", f"bridge: not commanding: {why}")
        self._waiting = why
        return why is None

    def _choose_scale(self) -> None:
        self._scale_chosen = True
        gain = self.session.js_gain
        if self.manual_max_given or self.thrusters is None or gain is None:
            log.warning("bridge: MANUAL_CONTROL scale: linear, a full deflection = %s (%s)",
                        self.w_max.tolist(), "--manual-max-wrench" if self.manual_max_given
                        else "no thrusters in the vehicle file" if self.thrusters is None
                        else "the vehicle reports no JS_GAIN_DEFAULT")
            return
        self.scale = ThrusterScale(self.thrusters, gain)
        log.warning("bridge: MANUAL_CONTROL scale from the vehicle's thrusters and ArduSub's "
                    "joystick gain %.2f: a full deflection = %s", gain,
                    np.round(self.scale.max_wrench, 2).tolist())

    def outgoing(self) -> list:
        """The session's requests due now (and the waiting reason, logged on change)."""
        self.ready()
        return self.session.outgoing()

    def closing(self) -> list:
        return self.session.closing()

    def delay(self, st: State) -> float | None:
        """The delay estimate against the firmware (its clock may run at a speed-up, so
        TIMESYNC's mapping does not hold); None for a vehicle that is not ArduPilot's."""
        if not self.session.firmware:
            return None
        return self.session.delay(time.monotonic() - self._arrival + self._turnaround)

    def _vehicle_heartbeat(self, m) -> None:
        if m.type == d.MAV_TYPE_GCS:
            return
        self.vehicle_heartbeats += 1
        armed = bool(m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
        if not armed or m.custom_mode != self.mode:
            self.vehicle_not_manual += 1
            self.warn.warn("mode", f"bridge: ArduSub is {'armed' if armed else 'DISARMED'} in "
                           f"mode {m.custom_mode} (we fly in {self.mode}): our commands reach "
                           "the thrusters only when it is armed in that mode")

    def target(self, st: State, ref: np.ndarray):
        """GUIDED: the SET_POSITION_TARGET_LOCAL_NED of the target ``ref`` (scenario NED m,
        rad), in the vehicle's local frame (less ``origin``), stamped with the state's
        vehicle time."""
        t_ms = (st.t_usec + (self.t0_us or 0)) // 1000
        return ardusub.position_target(self.target_system, t_ms, ref[:3] - self.origin, ref[5])

    def command(self, st: State, frame: int, tau: np.ndarray, flags: int):
        self._turnaround += 0.1 * (time.monotonic() - self._arrival - self._turnaround)
        if self.scale is not None:
            axes, clipped = self.scale.to_manual(tau)
        else:
            axes, clipped = ardusub.wrench_to_manual(tau, self.w_max)
        if clipped.any():
            self.saturated_cmds += 1
            names = [a for a, c in zip(ardusub.AXES, clipped, strict=True) if c]
            for a in names:
                self.saturated_by_axis[a] += 1
            self.warn.warn("saturated", f"bridge: wrench {np.round(tau, 1).tolist()} saturates "
                           f"MANUAL_CONTROL on {''.join(names)} (max {self.w_max.tolist()})")
        m = ardusub.manual_control(self.target_system, axes)
        if self.scale is not None:
            pwm = manual_to_pwm(self.scale.thrusters, axes, self.scale.gain)
            self.session.note_command(st.t_usec + (self.t0_us or 0), pwm)
            return m, self.scale.thrusters.wrench(pwm)
        return m, ardusub.manual_to_wrench(m, self.w_max)

    def counters(self) -> dict:
        return {"saturated_cmds": self.saturated_cmds,
                "saturated_by_axis": dict(self.saturated_by_axis),
                "states_unpaired": self.assembler.unpaired,
                "states_skewed": self.assembler.skewed,
                "vehicle_heartbeats": self.vehicle_heartbeats,
                "vehicle_not_manual": self.vehicle_not_manual,
                "flies": "GUIDED" if self.guided else "MANUAL",
                "manual_scale": "thrusters" if self.scale is not None else "linear",
                "manual_max_wrench": (self.scale.max_wrench if self.scale is not None
                                      else self.w_max).tolist(),
                "t0_vehicle_s": None if self.t0_last_us is None else self.t0_last_us / 1e6,
                "origin": self.origin.tolist(), **self.session.counters()}
