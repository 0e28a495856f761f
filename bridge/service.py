"""``auv-hil bridge``: decode the vehicle's state, run the controller, send the wrench.

Lockstep: one controller step per new state; a repeated state (the plant re-sent it because our
wrench was lost) gets the cached wrench again, never a second controller step; a state whose time
goes backwards is a plant restart: the controller is reset.

Real time: the controller runs every Ts of wall-clock time on the newest state it has. A tick with
no new state since the last one counts as stale; a state older than ``state_timeout`` is not used
at all (nothing is sent, the vehicle's own failsafe takes over); a step that overruns Ts is a
deadline miss.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from auv_hil.controllers import make_controller
from auv_hil.dynamics import Model
from auv_hil.transport.impair import Impairment
from auv_hil.scenario import load_scenario
from auv_hil.service import RateLimitedLog, StopFlag, Tlog, write_stats
from auv_hil.transport import open_transport
from auv_hil.vehicle import load_vehicle
from auv_hil.wire import dialect as d
from auv_hil.wire import messages as msg
from auv_hil.wire.codec import Codec

log = logging.getLogger("auv_hil.bridge")


@dataclass
class BridgeConfig:
    controller: str
    connect: str
    scenario: str
    clock: str = "lockstep"
    stats_json: str | None = None
    tlog: str | None = None
    qp: str | None = None
    sysid: int = 255 - 1
    compid: int = d.MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 1
    target_component: int = 1
    state_timeout: float = 0.5
    zenoh_connect: str | None = None
    impairment: Impairment = field(default_factory=Impairment)


@dataclass
class BridgeStats:
    states_received: int = 0
    states_duplicate: int = 0
    state_rejected_invalid: int = 0
    frames_malformed: int = 0
    plant_resets: int = 0
    cmds_sent: int = 0
    cmd_resends: int = 0
    stale_ticks: int = 0
    state_timeouts: int = 0
    deadline_misses: int = 0
    qp_failures: int = 0
    fallbacks: int = 0


class BridgeService:
    def __init__(self, cfg: BridgeConfig, stop: StopFlag | None = None) -> None:
        self.cfg = cfg
        self.sc = load_scenario(cfg.scenario)
        model = Model.from_vehicle(load_vehicle(self.sc.vehicle))
        self.ctrl = make_controller(cfg.controller, model, self.sc.Ts, qp=cfg.qp)
        t = open_transport(cfg.connect, "controller", cfg.target_system, cfg.zenoh_connect)
        self.transport = cfg.impairment.wrap(t)
        self.codec = Codec(cfg.sysid, cfg.compid)
        self.tlog = Tlog(cfg.tlog)
        self.stats = BridgeStats()
        self.stop = stop if stop is not None else StopFlag()
        self.warn = RateLimitedLog()
        self.step_us: list[float] = []
        self._last_hb = -1e9
        self._last_t: int | None = None
        self._cached: bytes | None = None

    def _send(self, frame: bytes) -> None:
        self.tlog.write(frame)
        self.transport.send(frame)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_hb >= 1.0:
            self._send(self.codec.pack(msg.heartbeat(d.MAV_TYPE_ONBOARD_CONTROLLER)))
            self._last_hb = now

    def _states(self, timeout: float) -> list[msg.State]:
        data = self.transport.recv(timeout)
        if data is None:
            return []
        self.tlog.write(data)
        before = self.codec.bad_frames
        out = []
        for m in self.codec.parse(data):
            if m.get_type() != "ODOMETRY":
                continue
            if m.get_srcSystem() != self.cfg.target_system:
                continue
            try:
                out.append(msg.read_odometry(m))
            except ValueError as exc:
                self.stats.state_rejected_invalid += 1
                self.warn.warn("state", f"bridge: state refused: {exc}")
        self.stats.frames_malformed += self.codec.bad_frames - before
        return out

    def _compute(self, st: msg.State) -> bytes:
        t = st.t_usec / 1e6
        t0 = time.perf_counter()
        tau = self.ctrl.step(t, st.eta, st.nu, self.sc.eta_ref(t))
        self.step_us.append((time.perf_counter() - t0) * 1e6)
        flags = (msg.WRENCH_FALLBACK if self.ctrl.info.fallback else 0) | (
            msg.WRENCH_SATURATED if self.ctrl.info.saturated else 0)
        self.stats.fallbacks += self.ctrl.info.fallback
        self.stats.qp_failures = self.ctrl.qp_failures
        frame = int(round(t / self.sc.Ts))
        return self.codec.pack(msg.wrench(st.t_usec, frame, tau, flags, self.cfg.target_system,
                                          self.cfg.target_component))

    def _accept(self, st: msg.State) -> str:
        """Classify a state against the last one: 'new', 'dup' or 'reset'."""
        self.stats.states_received += 1
        if self._last_t is not None and st.t_usec == self._last_t:
            self.stats.states_duplicate += 1
            return "dup"
        kind = "new"
        if self._last_t is not None and st.t_usec < self._last_t:
            self.stats.plant_resets += 1
            log.warning("bridge: state time went back (%d -> %d us): plant restarted, "
                        "controller reset", self._last_t, st.t_usec)
            self.ctrl.reset()
            kind = "reset"
        self._last_t = st.t_usec
        return kind

    def run_lockstep(self) -> None:
        while not self.stop:
            self._heartbeat()
            for st in self._states(0.2):
                if self._accept(st) == "dup":
                    if self._cached is not None:
                        self._send(self._cached)
                        self.stats.cmd_resends += 1
                    continue
                self._cached = self._compute(st)
                self._send(self._cached)
                self.stats.cmds_sent += 1

    def run_realtime(self) -> None:
        Ts = self.sc.Ts
        newest: msg.State | None = None
        newest_wall = 0.0
        used_t: int | None = None
        next_tick = time.monotonic()
        while not self.stop:
            self._heartbeat()
            now = time.monotonic()
            if now < next_tick:
                for st in self._states(next_tick - now):
                    if newest is None or st.t_usec != newest.t_usec:
                        kind = self._accept(st)
                        if kind != "dup" and (newest is None or kind == "reset"
                                              or st.t_usec > newest.t_usec):
                            newest, newest_wall = st, time.monotonic()
                continue
            late = now - next_tick
            next_tick += Ts
            if late > Ts:
                self.stats.deadline_misses += 1
                next_tick = now + Ts
            if newest is None:
                continue
            if now - newest_wall > self.cfg.state_timeout:
                self.stats.state_timeouts += 1
                self.warn.warn("timeout", "bridge: state older than "
                               f"{self.cfg.state_timeout} s; not commanding")
                continue
            if used_t == newest.t_usec:
                self.stats.stale_ticks += 1
            used_t = newest.t_usec
            c0 = time.monotonic()
            self._send(self._compute(newest))
            self.stats.cmds_sent += 1
            if time.monotonic() - c0 > Ts:
                self.stats.deadline_misses += 1

    def run(self) -> dict:
        try:
            if self.cfg.clock == "lockstep":
                self.run_lockstep()
            else:
                self.run_realtime()
        finally:
            out = self.summary()
            write_stats(self.cfg.stats_json, out)
            self.transport.close()
            self.tlog.close()
        return out

    def summary(self) -> dict:
        s = asdict(self.stats)
        a = np.asarray(self.step_us) if self.step_us else np.zeros(1)
        s["step_us"] = {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}
        s["controller"] = self.cfg.controller
        return s
