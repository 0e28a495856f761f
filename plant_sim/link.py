"""The plant's side of the link: framing out, validation in, counters, tlog, GCS stream."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from auv_hil.link.transport import open_transport
from auv_hil.link.transport.base import check_exposure
from auv_hil.link.transport.udp import UdpSender
from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.signing import load_key
from auv_hil.service.runtime import RateLimitedLog, Tlog
from plant_sim.config import PlantConfig


@dataclass
class PlantStats:
    """Counters written to --stats-json."""

    state_msgs_sent: int = 0
    state_resends: int = 0
    cmds_received: int = 0
    cmds_accepted: int = 0
    cmds_flagged_fallback: int = 0
    cmds_rejected_signature: int = 0
    cmds_rejected_invalid: int = 0
    cmds_wrong_target: int = 0
    cmds_duplicate: int = 0
    cmds_stale: int = 0
    frames_malformed: int = 0
    frames_gap: int = 0
    failsafe_events: int = 0
    failsafe_s: float = 0.0
    timesync_replies: int = 0
    gcs_msgs_sent: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Command:
    """A validated wrench command."""

    t_usec: int        # the state it answers (AUV_WRENCH), or an arrival count (MANUAL_CONTROL)
    frame: int
    tau: np.ndarray
    flags: int
    stamped: bool = True


class PlantLink:
    """Owns the peer transport, the optional GCS sender, the codec and the tlog."""

    def __init__(self, cfg: PlantConfig, sigma: np.ndarray) -> None:
        self.cfg = cfg
        self.stats = PlantStats()
        self.codec = Codec(cfg.sysid, cfg.compid)
        check_exposure([cfg.listen, cfg.gcs, cfg.zenoh_connect], cfg.signing_key is not None,
                       cfg.insecure, "plant")
        if cfg.signing_key:
            self.codec.setup_signing(load_key(cfg.signing_key))
        self.sigma = sigma
        t = open_transport(cfg.listen, "vehicle", cfg.sysid, cfg.zenoh_connect)
        self.transport = cfg.impairment.wrap(t)
        self.gcs = UdpSender(cfg.gcs) if cfg.gcs else None
        self.tlog = Tlog(cfg.tlog)
        self.warn = RateLimitedLog()
        self.max_wrench = np.asarray(cfg.max_wrench, float)
        self.manual_max = np.asarray(cfg.manual_max_wrench, float)
        self.ardusub = cfg.profile == "ardusub"
        self._manual_count = 0
        self._t0_wall = time.monotonic()

    # -- outgoing ---------------------------------------------------------------------------
    def _out(self, m, gcs_too: bool = False) -> None:
        frame = self.codec.pack(m)
        self.tlog.write(frame)
        self.transport.send(frame)
        if gcs_too and self.gcs is not None:
            self.gcs.send(frame)
            self.stats.gcs_msgs_sent += 1

    def send_state(self, t: float, meas: np.ndarray, resend: bool = False) -> None:
        """The INS measurement at simulation time t (s): ODOMETRY, or with the ardusub profile
        ATTITUDE + LOCAL_POSITION_NED (time_boot_ms = simulation time)."""
        if self.ardusub:
            for m in ardusub.telemetry(round(t * 1e3), meas[:6], meas[6:]):
                self._out(m, gcs_too=True)
        else:
            self._out(msg.odometry(round(t * 1e6), meas[:6], meas[6:], self.sigma), gcs_too=True)
        self.stats.state_msgs_sent += 1
        self.stats.state_resends += resend

    def send_heartbeat(self) -> None:
        if self.ardusub:  # an armed ArduSub in MANUAL mode
            hb = d.MAVLink_heartbeat_message(
                d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
                ardusub.ARDUSUB_MODE_MANUAL, d.MAV_STATE_ACTIVE, 3)
            self._out(hb, gcs_too=True)
        else:
            self._out(msg.heartbeat(d.MAV_TYPE_SUBMARINE), gcs_too=True)

    def send_gcs(self, t: float, eta: np.ndarray, nu: np.ndarray, R: np.ndarray) -> None:
        if self.gcs is None:
            return
        for m in msg.gcs_messages(round(t * 1e3), eta, nu, R):
            frame = self.codec.pack(m)
            self.tlog.write(frame)
            self.gcs.send(frame)
            self.stats.gcs_msgs_sent += 1

    # -- incoming ---------------------------------------------------------------------------
    def poll(self, timeout: float, sim_time: float | None = None) -> list[Command]:
        """Wait up to ``timeout`` s for one datagram; return the valid commands it carried.
        TIMESYNC is answered with ``sim_time`` (s); while the clock is not running (None) it is
        not answered, so a controller never maps our stamps onto a clock that is not there."""
        data = self.transport.recv(timeout)
        cmds: list[Command] = []
        if data is None:
            return cmds
        self.tlog.write(data)
        before, before_sig = self.codec.bad_frames, self.codec.bad_signatures
        for m in self.codec.parse(data):
            kind = m.get_type()
            if kind == ("MANUAL_CONTROL" if self.ardusub else "AUV_WRENCH"):
                self.stats.cmds_received += 1
                c = self._validate_manual(m) if self.ardusub else self._validate(m)
                if c is not None:
                    cmds.append(c)
            elif kind == "TIMESYNC" and m.tc1 == 0 and sim_time is not None:
                # tc1 on the simulation clock, so the controller can map state stamps
                self._out(d.MAVLink_timesync_message(max(1, round(sim_time * 1e9)), m.ts1))
                self.stats.timesync_replies += 1
        bad_sig = self.codec.bad_signatures - before_sig
        if bad_sig:
            self.stats.cmds_rejected_signature += bad_sig
            self.warn.warn("signature", f"plant: refused {bad_sig} frame(s) with a missing, "
                           "wrong or replayed signature")
        bad = self.codec.bad_frames - before
        if bad:
            self.stats.frames_malformed += bad
            self.warn.warn("malformed", f"plant: dropped {bad} malformed frame(s)")
        return cmds

    def _refuse(self, kind: str, text: str) -> None:
        """Count a refused command (``kind`` "target" also as a wrong target) and log it."""
        self.stats.cmds_rejected_invalid += 1
        self.stats.cmds_wrong_target += kind == "target"
        self.warn.warn(kind, f"plant: {text}")

    def _validate_manual(self, m) -> Command | None:
        if m.target != self.cfg.sysid:
            return self._refuse("target", f"MANUAL_CONTROL for system {m.target} refused (we "
                                f"are {self.cfg.sysid})")
        why = ardusub.manual_error(m)
        if why is not None:
            return self._refuse("range", f"{why}: refused")
        self._manual_count += 1
        return Command(self._manual_count, -1, ardusub.manual_to_wrench(m, self.manual_max), 0,
                       stamped=False)

    def _validate(self, m) -> Command | None:
        if m.target_system not in (0, self.cfg.sysid) or m.target_component not in (
                0, self.cfg.compid):
            return self._refuse("target", f"wrench for {m.target_system}/{m.target_component}"
                                f" refused (we are {self.cfg.sysid}/{self.cfg.compid})")
        tau = msg.read_wrench(m)
        if not all(math.isfinite(v) for v in tau):
            return self._refuse("nonfinite", "non-finite wrench refused")
        if np.any(np.abs(tau) > self.max_wrench):
            return self._refuse("range", f"wrench {np.round(tau, 1).tolist()} beyond the "
                                f"configured limits {self.max_wrench.tolist()} refused")
        if m.flags & msg.WRENCH_FALLBACK:
            self.stats.cmds_flagged_fallback += 1
        return Command(int(m.time_usec), int(m.frame), tau, int(m.flags))

    def close(self) -> None:
        self.transport.close()
        if self.gcs is not None:
            self.gcs.close()
        self.tlog.close()
