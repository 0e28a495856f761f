"""What the bridge asks of an ArduSub before and while it flies it, and why it is waiting.

Measured on ArduSub's SITL firmware (figures in ``docs/operations.md``): LOCAL_POSITION_NED comes
only once the EKF has a position (15 s of vehicle time with the fast warm-up parameters, 41 s
without), arming is accepted once it has, default streams are 10 Hz or less, and MANUAL_CONTROL
is taken only from the GCS named by ``MAV_GCS_SYSID`` (formerly ``SYSID_MYGCS``). So, in order:

1. on the vehicle's first heartbeat: ask for ATTITUDE and LOCAL_POSITION_NED at ``stream_hz``
   and SERVO_OUTPUT_RAW at ``servo_hz`` (SET_MESSAGE_INTERVAL, repeated until acknowledged),
   and read ``JS_GAIN_DEFAULT`` and the GCS id (PARAM_REQUEST_READ; a vehicle that does not
   answer within ``PARAM_WAIT_S`` is taken as it is, with the linear MANUAL_CONTROL scale);
2. wait for a position; then, with ``arm`` on, ask for MANUAL (MAV_CMD_DO_SET_MODE) and arm
   (MAV_CMD_COMPONENT_ARM_DISARM), then, if ``mode`` is GUIDED, ask for GUIDED, repeating
   once a second of vehicle time until the heartbeat says armed in that mode;
3. command while armed in it (MANUAL_CONTROL in MANUAL, the target in GUIDED); disarm on exit
   if we armed it.

:meth:`waiting_for` says why the bridge is not commanding (no heartbeat, GCS id mismatch, no
position, parameters pending, wrong mode, not armed), the service logs it. The vehicle's clock
rate against ours (the SITL speed-up) is estimated from ATTITUDE stamps, for the delay estimate.

The delay itself, from a state's stamp until the wrench computed from it reaches the thrusters,
is measured on the vehicle's own outputs when the bridge knows which PWM its command gives (the
thruster scale): SERVO_OUTPUT_RAW streams at ``servo_hz`` and the first report showing a
command's PWM, less half a report period, ends that command's sample; the estimate is the median
of the recent samples (``MIN_SAMPLES`` or more). Until then it is ``fw_latency_s`` plus our own
turnaround at the vehicle's clock rate.
"""

from __future__ import annotations

import logging
import time
from collections import deque

from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d

PARAM_WAIT_S = 3.0          # wall: a vehicle that answers no parameter request by then has none
HEARTBEAT_LOST_S = 3.0      # wall, at a vehicle clock of 1x or faster (a slower one stretches it)
HEARTBEAT_LOST_MAX_S = 30.0 # wall, however slow the vehicle's clock
RETRY_VEHICLE_S = 1.0       # vehicle time between repeated requests ...
RETRY_MIN_WALL_S = 0.1      # ... but never more often than this (wall)
RETRY_MAX_WALL_S = 2.0      # ... and at least this often (wall) whatever the vehicle's clock
GCS_SYSID_PARAMS = ("MAV_GCS_SYSID", "SYSID_MYGCS")   # ArduSub 4.7 / before
GAIN_PARAM = "JS_GAIN_DEFAULT"
GYRO_FILTER_PARAM = "INS_GYRO_FILTER"   # Hz: the low-pass the reported body rates pass
GYRO_FILTER_WARN_HZ = 60.0
log = logging.getLogger("auv_hil.bridge")
_MODE_NAMES = {ardusub.ARDUSUB_MODE_MANUAL: "MANUAL", ardusub.ARDUSUB_MODE_GUIDED: "GUIDED"}
STATE_IDS = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
MIN_SAMPLES = 10            # delay samples before the measured delay is used
PENDING_S = 0.5             # vehicle s a command waits for its PWM to show, at most
PWM_CHANGE_US = 3           # a command is timed only if its PWM differs from the last by this


class ArduSubSession:
    """The vehicle's side of the conversation (see the module docstring). ``sysid`` is ours."""

    def __init__(self, target: int, sysid: int, arm: bool = True, stream_hz: float = 50.0,
                 fw_latency_s: float = 0.012, servo_hz: float = 200.0,
                 mode: int = ardusub.ARDUSUB_MODE_MANUAL) -> None:
        self.target, self.sysid, self.arm = target, sysid, arm
        self.want_mode = mode     # MANUAL (our sticks) or GUIDED (ArduSub flies our target)
        self.stream_hz, self.fw_latency_s, self.servo_hz = stream_hz, fw_latency_s, servo_hz
        self.intervals = {**dict.fromkeys(STATE_IDS, stream_hz),
                          d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_hz}
        self._pending: deque[tuple[int, tuple[int, ...]]] = deque(maxlen=64)
        self._last_pwm: tuple[int, ...] | None = None
        self.delay_samples: deque[float] = deque(maxlen=50)
        self.hb_wall: float | None = None
        self.armed = False
        self.mode: int | None = None
        self.position_seen = False
        self.params: dict[str, float] = {}
        self.param_deadline: float | None = None
        self.interval_acks = 0
        self.we_armed = False
        self.arm_requests = 0
        self.mode_requests = 0
        self.statustext: deque[str] = deque(maxlen=20)
        self._last_req: dict[str, tuple[float, float]] = {}   # kind -> (wall, vehicle s)
        self._clock: deque[tuple[float, float]] = deque(maxlen=200)   # (wall, vehicle s)
        self.vehicle_s = 0.0

    # -- incoming -----------------------------------------------------------------------------
    def on_message(self, m) -> None:
        kind, now = m.get_type(), time.monotonic()
        if kind == "HEARTBEAT":
            if m.type == d.MAV_TYPE_GCS:
                return
            if self.hb_wall is None:
                self.param_deadline = now + PARAM_WAIT_S
            self.hb_wall = now
            self.armed = bool(m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = int(m.custom_mode)
        elif kind == "COMMAND_ACK":
            if m.command == d.MAV_CMD_SET_MESSAGE_INTERVAL and m.result == d.MAV_RESULT_ACCEPTED:
                self.interval_acks += 1
        elif kind == "PARAM_VALUE":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            self.params[name] = float(m.param_value)
            if name == GYRO_FILTER_PARAM and m.param_value < GYRO_FILTER_WARN_HZ:
                log.warning("bridge: ArduSub's %s is %.0f Hz: the body rates it reports lag by "
                            "that low-pass; a light vehicle's fast axes may limit-cycle (raise "
                            "it, e.g. to 120 Hz)", GYRO_FILTER_PARAM, m.param_value)
        elif kind == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.statustext.append(text.rstrip("\x00"))
        elif kind == "SERVO_OUTPUT_RAW":
            self._servo(m)
        elif kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
            self.vehicle_s = m.time_boot_ms / 1e3
            if kind == "LOCAL_POSITION_NED":
                self.position_seen = True
            else:
                if self._clock and self.vehicle_s < self._clock[-1][1]:
                    self._clock.clear()           # the firmware restarted
                self._clock.append((now, self.vehicle_s))

    def note_command(self, t_state_us: int, pwm) -> None:
        """A command computed from the state stamped ``t_state_us`` (vehicle time) will put
        ``pwm`` on the thrusters: time it if that differs from the last one."""
        pwm = tuple(int(v) for v in pwm)
        if self._last_pwm is None or max(abs(a - b) for a, b in zip(pwm, self._last_pwm,
                                                                     strict=True)) >= PWM_CHANGE_US:
            self._pending.append((t_state_us, pwm))
        self._last_pwm = pwm

    def _servo(self, m) -> None:
        out = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw,
               m.servo6_raw, m.servo7_raw, m.servo8_raw)
        t = int(m.time_usec)
        while self._pending and t - self._pending[0][0] > PENDING_S * 1e6:
            self._pending.popleft()
        for i, (ts, pwm) in enumerate(self._pending):
            n = len(pwm)
            if ts <= t and all(abs(a - b) <= 1 for a, b in zip(pwm, out[:n], strict=True)):
                self.delay_samples.append((t - ts) / 1e6 - 0.5 / self.servo_hz)
                for _ in range(i + 1):
                    self._pending.popleft()
                return

    def measured_delay(self) -> float | None:
        """The median of the recent delay samples (s), or None with too few."""
        if len(self.delay_samples) < MIN_SAMPLES:
            return None
        return float(sorted(self.delay_samples)[len(self.delay_samples) // 2])

    # -- state --------------------------------------------------------------------------------
    @property
    def gcs_sysid(self) -> float | None:
        for p in GCS_SYSID_PARAMS:
            if p in self.params:
                return self.params[p]
        return None

    @property
    def params_done(self) -> bool:
        answered = GAIN_PARAM in self.params and self.gcs_sysid is not None
        return answered or (self.param_deadline is not None
                            and time.monotonic() > self.param_deadline)

    @property
    def firmware(self) -> bool:
        """Whether the vehicle answered our parameter requests (a real ArduPilot does)."""
        return GAIN_PARAM in self.params

    @property
    def js_gain(self) -> float | None:
        return self.params.get(GAIN_PARAM)

    def heartbeat_alive(self) -> bool:
        """A heartbeat within HEARTBEAT_LOST_S of wall time, stretched by a vehicle clock that
        runs slower than ours (a SITL held by a slow loop sends its 1 Hz heartbeat in vehicle
        time), up to HEARTBEAT_LOST_MAX_S."""
        if self.hb_wall is None:
            return False
        rate = self.vehicle_rate()
        limit = HEARTBEAT_LOST_S if rate is None or rate >= 1.0 else min(
            HEARTBEAT_LOST_S / max(rate, 1e-3), HEARTBEAT_LOST_MAX_S)
        return time.monotonic() - self.hb_wall < limit

    def waiting_for(self) -> str | None:
        """Why the bridge is not commanding, or None when it may (armed in its mode, ready)."""
        if not self.heartbeat_alive():
            return (f"no heartbeat from system {self.target}" if self.hb_wall is None else
                    f"the heartbeat of system {self.target} is lost")
        gcs = self.gcs_sysid
        if gcs is not None and int(gcs) != self.sysid:
            return (f"GCS sysid mismatch: ArduSub takes MANUAL_CONTROL only from system "
                    f"{int(gcs)} (MAV_GCS_SYSID), we are {self.sysid}")
        if not self.position_seen:
            return "no position yet: ArduSub's EKF sends no LOCAL_POSITION_NED until it has one"
        if not self.params_done:
            return f"waiting for ArduSub's parameters ({GAIN_PARAM}, MAV_GCS_SYSID)"
        want = _MODE_NAMES[self.want_mode]
        if not self.armed:
            return "ArduSub is disarmed" + (": arming (in MANUAL)" if self.arm else
                                            f" (--no-arm: arm it in {want} yourself)")
        if self.mode != self.want_mode:
            return (f"ArduSub is in mode {self.mode}, not {want} "
                    f"({self.want_mode})" + (f": asking for {want}" if self.arm
                                             else " (--no-arm: set it yourself)"))
        return None

    def vehicle_rate(self) -> float | None:
        """Vehicle seconds per wall second over the recent ATTITUDE stamps (the speed-up)."""
        if len(self._clock) < 20:
            return None
        (w0, v0), (w1, v1) = self._clock[0], self._clock[-1]
        return (v1 - v0) / (w1 - w0) if w1 - w0 > 0.05 else None

    def delay(self, turnaround_wall: float) -> float | None:
        """Expected vehicle time from a state's stamp until a wrench sent ``turnaround_wall`` s
        of our time after its arrival reaches the thrusters; None until the rate is known."""
        measured = self.measured_delay()
        if measured is not None:
            return measured
        rate = self.vehicle_rate()
        if rate is None:
            return None
        return self.fw_latency_s + rate * turnaround_wall

    # -- outgoing -----------------------------------------------------------------------------
    def _due(self, kind: str) -> bool:
        """Whether a request of ``kind`` may go (again) now: a second of vehicle time (and at
        least RETRY_MIN_WALL_S) after the last, or RETRY_MAX_WALL_S of ours, or after a
        firmware restart."""
        now = time.monotonic()
        last = self._last_req.get(kind)
        if last is not None:
            wall, veh = now - last[0], self.vehicle_s - last[1]
            if not ((wall >= RETRY_MIN_WALL_S and veh >= RETRY_VEHICLE_S)
                    or wall >= RETRY_MAX_WALL_S or veh < 0):
                return False
        self._last_req[kind] = (now, self.vehicle_s)
        return True

    def _command(self, cmd: int, *params: float) -> d.MAVLink_command_long_message:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        return d.MAVLink_command_long_message(self.target, 1, cmd, 0, *p)

    def outgoing(self) -> list[d.MAVLink_message]:
        """The requests due now (see the module docstring)."""
        if not self.heartbeat_alive():
            return []
        out: list[d.MAVLink_message] = []
        if self.interval_acks < len(self.intervals) and self._due("interval"):
            out += [self._command(d.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz)
                    for mid, hz in self.intervals.items()]
        if not self.params_done and self._due("params"):
            out += [d.MAVLink_param_request_read_message(self.target, 1, name.encode(), -1)
                    for name in (GAIN_PARAM, GYRO_FILTER_PARAM, *GCS_SYSID_PARAMS)
                    if name not in self.params]
        why = self.waiting_for()
        if self.arm and why is not None and self.position_seen and self.params_done:
            # arm in MANUAL (sticks neutral: nothing moves), then the mode we fly in
            mode = ardusub.ARDUSUB_MODE_MANUAL if not self.armed else self.want_mode
            if self.mode != mode and self._due("mode"):
                out.append(self._command(d.MAV_CMD_DO_SET_MODE,
                                         d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode))
                self.mode_requests += 1
            elif self.mode == mode and not self.armed and self._due("arm"):
                out.append(self._command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1))
                self.arm_requests += 1
                self.we_armed = True
        return out

    def closing(self) -> list[d.MAVLink_message]:
        """On exit: disarm, if we armed the vehicle."""
        if not self.we_armed:
            return []
        return [self._command(d.MAV_CMD_COMPONENT_ARM_DISARM, 0)] * 3

    def counters(self) -> dict:
        return {"vehicle_answered_params": self.firmware, "js_gain": self.js_gain,
                "gyro_filter_hz": self.params.get(GYRO_FILTER_PARAM),
                "gcs_sysid": self.gcs_sysid, "arm_requests": self.arm_requests,
                "mode_requests": self.mode_requests, "interval_acks": self.interval_acks,
                "vehicle_rate": self.vehicle_rate(),
                "measured_delay_ms": (None if (md := self.measured_delay()) is None
                                      else md * 1e3), "delay_samples": len(self.delay_samples),
                "statustext_tail": list(self.statustext)[-5:]}
