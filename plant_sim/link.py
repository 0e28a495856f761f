"""The plant's side of the link: the vehicle profile (native or ArduSub) over one
:class:`~auv_hil.link.endpoint.Endpoint`.

A profile says what the vehicle sends (its heartbeat, its state messages) and which incoming
message is a command, and turns a command message into a validated :class:`Command` or a refusal.
:class:`PlantLink` counts what it receives and refuses; what the service does with a valid
command (accept, duplicate, stale) is counted by the service.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from auv_hil.link import ardusub as ardusub_state
from auv_hil.link.endpoint import Endpoint, EndpointSpec
from auv_hil.link.screen import FrameScreen, field_offset
from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from plant_sim.config import PlantConfig


@dataclass
class PlantStats:
    """Counters written to --stats-json (the link's refusals are added by :meth:`as_dict`)."""

    state_msgs_sent: int = 0
    state_resends: int = 0
    cmds_received: int = 0
    cmds_accepted: int = 0
    cmds_flagged_fallback: int = 0
    cmds_rejected_invalid: int = 0
    cmds_wrong_target: int = 0
    cmds_duplicate: int = 0
    cmds_stale: int = 0
    frames_gap: int = 0
    failsafe_events: int = 0
    failsafe_s: float = 0.0
    timesync_replies: int = 0


@dataclass
class Command:
    """A validated wrench command."""

    t_usec: int        # the state it answers (AUV_WRENCH), or an arrival count (MANUAL_CONTROL)
    frame: int
    tau: np.ndarray | None   # None: refused (non-finite or beyond the limits), never applied
    flags: int
    stamped: bool = True

    @property
    def refused(self) -> bool:
        return self.tau is None


class Refusal(Exception):
    """A command message that is well formed but not acceptable; ``kind`` names the counter.
    ``answers`` is the refused :class:`Command` (``tau`` None) when the message is ours and
    says which state it answers: lockstep then knows that frame's command will not come."""

    def __init__(self, kind: str, text: str, answers: Command | None = None) -> None:
        super().__init__(text)
        self.kind = kind
        self.answers = answers


class NativeVehicle:
    """The auv-hil plant: ODOMETRY out, AUV_WRENCH in."""

    command_type = "AUV_WRENCH"
    command_cls = d.MAVLink_auv_wrench_message
    target_field = "target_system"

    def __init__(self, cfg: PlantConfig, sigma: np.ndarray) -> None:
        self.sysid, self.compid = cfg.sysid, cfg.compid
        self.sigma = sigma
        self.max_wrench = np.asarray(cfg.max_wrench, float)

    def heartbeat(self) -> d.MAVLink_message:
        return msg.heartbeat(d.MAV_TYPE_SUBMARINE)

    def state_messages(self, t: float, meas: np.ndarray) -> list[d.MAVLink_message]:
        return [msg.odometry(round(t * 1e6), meas[:6], meas[6:], self.sigma)]

    def command(self, m) -> Command:
        if m.target_system not in (0, self.sysid) or m.target_component not in (0, self.compid):
            raise Refusal("target", f"wrench for {m.target_system}/{m.target_component} refused "
                          f"(we are {self.sysid}/{self.compid})")
        tau = msg.read_wrench(m)
        refused = Command(int(m.time_usec), int(m.frame), None, int(m.flags))
        if not all(math.isfinite(v) for v in tau):
            raise Refusal("nonfinite", "non-finite wrench refused", refused)
        if np.any(np.abs(tau) > self.max_wrench):
            raise Refusal("range", f"wrench {np.round(tau, 1).tolist()} beyond the configured "
                          f"limits {self.max_wrench.tolist()} refused", refused)
        return Command(int(m.time_usec), int(m.frame), tau, int(m.flags))


class ArduSubVehicle:
    """An armed ArduSub in MANUAL mode: ATTITUDE + LOCAL_POSITION_NED out (time_boot_ms =
    simulation time), MANUAL_CONTROL in, scaled by ``manual_max`` (``--manual-max-wrench``)."""

    command_type = "MANUAL_CONTROL"
    command_cls = d.MAVLink_manual_control_message
    target_field = "target"

    def __init__(self, cfg: PlantConfig) -> None:
        self.sysid = cfg.sysid
        self.manual_max = np.asarray(cfg.manual_max, float)
        self._count = 0

    def heartbeat(self) -> d.MAVLink_message:
        return d.MAVLink_heartbeat_message(
            d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
            d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
            ardusub.ARDUSUB_MODE_MANUAL, d.MAV_STATE_ACTIVE, 3)

    def state_messages(self, t: float, meas: np.ndarray) -> list[d.MAVLink_message]:
        return ardusub_state.telemetry(round(t * 1e3), meas[:6], meas[6:])

    def command(self, m) -> Command:
        if m.target != self.sysid:
            raise Refusal("target", f"MANUAL_CONTROL for system {m.target} refused (we are "
                          f"{self.sysid})")
        why = ardusub.manual_error(m)
        if why is not None:
            raise Refusal("range", f"{why}: refused")
        self._count += 1
        return Command(self._count, -1, ardusub.manual_to_wrench(m, self.manual_max), 0,
                       stamped=False)


class PlantLink:
    """The vehicle's endpoint with its profile: states and heartbeats out, commands in."""

    def __init__(self, cfg: PlantConfig, sigma: np.ndarray) -> None:
        self.stats = PlantStats()
        self.profile = (ArduSubVehicle(cfg) if cfg.profile == "ardusub"
                        else NativeVehicle(cfg, sigma))
        cmd = self.profile.command_cls
        screen = FrameScreen(
            (d.MAVLINK_MSG_ID_HEARTBEAT, d.MAVLINK_MSG_ID_TIMESYNC, cmd.id),
            {cmd.id: field_offset(cmd, self.profile.target_field)}, (cfg.sysid,))
        self.endpoint = Endpoint(EndpointSpec(
            name="plant", url=cfg.listen, side="vehicle", sysid=cfg.sysid, compid=cfg.compid,
            topic_sysid=cfg.sysid, zenoh_connect=cfg.zenoh_connect, signing_key=cfg.signing_key,
            insecure=cfg.insecure, impairment=cfg.impairment, tlog=cfg.tlog, gcs=cfg.gcs,
            busy_poll_us=cfg.busy_poll_us), screen)
        self.warn = self.endpoint.warn

    @property
    def has_peer(self) -> bool:
        return self.endpoint.has_peer

    @property
    def rejected_invalid(self) -> int:
        """Commands refused as invalid, those the screen refused for another system included."""
        return self.stats.cmds_rejected_invalid + self.endpoint.wrong_target

    def as_dict(self) -> dict:
        """The counters, the link's refusals included (a command for another system refused
        by the screen counts as received, refused and wrong target, as one the profile
        refuses)."""
        endpoint = self.endpoint
        out = asdict(self.stats)
        for k in ("cmds_received", "cmds_rejected_invalid", "cmds_wrong_target"):
            out[k] += endpoint.wrong_target
        return {**out, "cmds_rejected_signature": endpoint.bad_signature,
                "frames_malformed": endpoint.malformed,
                "frames_malformed_by_kind": endpoint.malformed_by_kind,
                "frames_rate_limited": endpoint.rate_limited,
                "datagrams_received": endpoint.datagrams, **endpoint.rates(),
                "gcs_msgs_sent": endpoint.gcs_sent}

    # -- outgoing ---------------------------------------------------------------------------
    def send_state(self, t: float, meas: np.ndarray, resend: bool = False) -> None:
        """The INS measurement ``meas`` = [eta; nu] at simulation time t (s), to the controller
        and the ground station."""
        for m in self.profile.state_messages(t, meas):
            self.endpoint.send(m, gcs_too=True)
        self.stats.state_msgs_sent += 1
        self.stats.state_resends += resend

    def send_heartbeat(self) -> None:
        """At most once a second."""
        self.endpoint.heartbeat(self.profile.heartbeat, gcs_too=True)

    def send_gcs(self, t: float, eta: np.ndarray, nu: np.ndarray, R: np.ndarray) -> None:
        """The true state for the ground station (ODOMETRY and friends)."""
        if self.endpoint.gcs is not None:
            self.endpoint.send_gcs(msg.gcs_messages(round(t * 1e3), eta, nu, R))

    # -- incoming ---------------------------------------------------------------------------
    def poll(self, timeout: float,
             sim_time: float | Callable[[], float] | None = None) -> list[Command]:
        """Wait up to ``timeout`` s for datagrams; return the commands they carried: valid ones,
        and refused ones that say which state they answer (``refused``, no wrench).
        TIMESYNC is answered with ``sim_time`` (s): a running clock is a callable, read when the
        request is answered, not when the wait began (a reply stamped at the wait's start is
        up to the wait old, and the controller's clock estimate then runs that much behind);
        while the clock is not running (None) it is not answered, so a controller never maps
        our stamps onto a clock that is not there."""
        cmds: list[Command] = []
        for m in self.endpoint.receive(timeout):
            kind = m.get_type()
            if kind == self.profile.command_type:
                self.stats.cmds_received += 1
                try:
                    c = self.profile.command(m)
                except Refusal as r:
                    self.stats.cmds_rejected_invalid += 1
                    self.stats.cmds_wrong_target += r.kind == "target"
                    self.warn.warn(r.kind, f"plant: {r}")
                    if r.answers is not None:
                        cmds.append(r.answers)
                    continue
                self.stats.cmds_flagged_fallback += bool(c.flags & msg.WRENCH_FALLBACK)
                cmds.append(c)
            elif kind == "TIMESYNC" and m.tc1 == 0 and sim_time is not None:
                # tc1 on the simulation clock, so the controller can map state stamps
                now = sim_time() if callable(sim_time) else sim_time
                self.endpoint.send(d.MAVLink_timesync_message(max(1, round(now * 1e9)), m.ts1))
                self.stats.timesync_replies += 1
        return cmds

    def close(self) -> None:
        self.endpoint.close()
