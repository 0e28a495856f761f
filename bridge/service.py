"""``auv-hil bridge``: decode the vehicle's state, run the controller, send the wrench.

Lockstep: one controller step per new state; a repeated state (the plant re-sent it because our
wrench was lost) gets the cached wrench again, never a second controller step; a state whose time
goes backwards is a plant restart: the controller is reset.

Real time: the controller runs once per control period Ts, on the first state at or after each
control instant k Ts (the newest state it has; a lost sample is replaced by the next one). It
keeps the vehicle's clock with TIMESYNC (offset from the minimum-RTT exchange) and, with
``predict`` on (the default in real time), computes for the state predicted forward by the
estimated delay -- state age + half the round trip + half a physics step -- under the wrench the
vehicle is still holding (``auv_hil.sim.predictor``). A state older than ``state_timeout`` is never
used (nothing is sent; the vehicle's failsafe takes over); a step computed from a state older than
Ts is counted as stale; a step that overruns Ts, or a control period skipped, is a deadline miss.

What it speaks to is ``bridge.autopilot``: the auv-hil plant (ODOMETRY / AUV_WRENCH), or with
``autopilot = "ardusub"`` an ArduSub flight controller, as its GCS (ATTITUDE + LOCAL_POSITION_NED /
MANUAL_CONTROL, real time only). Under systemd it reports READY, WATCHDOG and STATUS from its loop
(``auv_hil.service.sdnotify``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from auv_hil.controllers import make_controller
from auv_hil.controllers.warmup import warm_up
from auv_hil.link.endpoint import Endpoint, EndpointSpec
from auv_hil.link.records import RecordStream, save_npz_atomic
from auv_hil.link.screen import FrameScreen
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.ardusub import GUIDED_CONTROLLER
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.service.histogram import DurationHistogram
from auv_hil.service.runtime import StopFlag, write_stats
from auv_hil.service.sdnotify import Notifier
from auv_hil.sim.predictor import Predictor
from bridge.autopilot import ArduSubLink, NativeLink
from bridge.clock import VehicleClock
from bridge.config import BridgeConfig
from bridge.operator import Operator

log = logging.getLogger("auv_hil.bridge")
# A state beyond these is refused as absurd (m, m/s, rad/s): no AUV gets there.
MAX_POSITION, MAX_SPEED, MAX_RATE = 1.0e5, 50.0, 50.0
GUIDED_REPEAT_S = 1.0   # ardusub-guided: the same target again after this (vehicle s), as a GCS


@dataclass
class BridgeStats:
    states_received: int = 0
    states_duplicate: int = 0
    states_stale: int = 0
    state_rejected_invalid: int = 0
    plant_resets: int = 0
    cmds_sent: int = 0
    cmd_resends: int = 0
    stale_ticks: int = 0
    state_timeouts: int = 0
    deadline_misses: int = 0
    delay_estimates_rejected: int = 0
    qp_failures: int = 0
    fallbacks: int = 0


class BridgeService:
    def __init__(self, cfg: BridgeConfig, stop: StopFlag | None = None,
                 notifier: Notifier | None = None) -> None:
        cfg.validate()
        self.cfg = cfg
        self.sc = load_scenario(cfg.scenario)
        veh = load_vehicle(self.sc.vehicle)
        self.link = (ArduSubLink(cfg.ardusub_options(), veh.thrusters)
                     if cfg.autopilot == "ardusub"
                     else NativeLink(cfg.target_system, cfg.target_component))
        self.model = model = Model.from_vehicle(veh)
        # ardusub-guided: no controller of ours; ArduSub's GUIDED flies the target we send
        self.guided = cfg.controller == GUIDED_CONTROLLER
        self._guided_sent: tuple[float, np.ndarray] | None = None   # (vehicle s, target)
        self.ctrl = None if self.guided else make_controller(
            cfg.controller, model, self.sc.Ts, qp=cfg.qp, kernels=cfg.kernels)
        # every kernel compiled (or loaded) before the link comes up and READY=1 is sent
        if self.ctrl is not None:
            warm_up(self.ctrl, self.sc.eta0, self.sc.nu0, self.sc.eta_ref(0.0))
        self._t_now = 0.0   # vehicle time of the state being served (for fault windows)
        if cfg.inject_qp_failure and self.ctrl is not None:
            self.ctrl.inject_qp_failure(lambda: any(
                a <= self._t_now < a + dur for a, dur in cfg.inject_qp_failure))
        self.predict = Predictor(model, kernels=cfg.kernels, surface_z=self.sc.surface_z)
        self.predict(self.sc.eta0, self.sc.nu0, np.zeros(6), 0.01)
        screen = FrameScreen((d.MAVLINK_MSG_ID_HEARTBEAT, d.MAVLINK_MSG_ID_TIMESYNC,
                              *self.link.state_ids), source=cfg.target_system)
        self.ep = Endpoint(EndpointSpec(
            name="bridge", url=cfg.connect, side="controller", sysid=self.link.sysid,
            compid=self.link.compid, topic_sysid=cfg.target_system,
            zenoh_connect=cfg.zenoh_connect, signing_key=cfg.signing_key, insecure=cfg.insecure,
            impairment=cfg.impairment, tlog=cfg.tlog, busy_poll_us=cfg.busy_poll_us), screen)
        # the operator's ground station (--gcs): its targets replace the schedule's
        self.operator = (Operator(EndpointSpec(
            name="operator", url=cfg.gcs, side="controller", sysid=self.link.sysid,
            compid=self.link.compid, topic_sysid=cfg.target_system,
            signing_key=cfg.signing_key, insecure=cfg.insecure),
            cfg.operator_envelope.in_frame(self.sc.surface_z)) if cfg.gcs else None)
        self.clock = VehicleClock()
        self.stats = BridgeStats()
        self.stop = stop if stop is not None else StopFlag()
        self.notify = notifier if notifier is not None else Notifier()
        self.warn = self.ep.warn
        # bounded whatever the run's length (streaming histograms, s)
        self.step_s = DurationHistogram()   # one controller step, prediction included
        self.delays = DurationHistogram()   # the delay predicted over, when predicting
        # --record, streamed: per step t, eta (6), nu (6) as received, tau (6) of the
        # controller and applied (6) as the vehicle decodes it
        self.rec = (RecordStream(cfg.record, {"t": 1, "eta": 6, "nu": 6, "tau": 6,
                                              "applied": 6}) if cfg.record else None)
        self._applied = np.zeros(6)        # the wrench the vehicle holds (what we last sent)
        self._last_t: int | None = None
        self._cached: bytes | None = None

    def reference(self, t: float) -> np.ndarray:
        """The target at vehicle time t (s): the scenario's schedule, or the operator's."""
        ref = self.sc.eta_ref(t)
        return ref if self.operator is None else self.operator.reference(ref)

    def _operator_tick(self) -> None:
        """Take the ground station's targets; send it our heartbeat and the target in force."""
        if self.operator is not None:
            t = 0.0 if self._last_t is None else self._last_t / 1e6
            realtime = self.cfg.clock == "realtime"
            self.operator.poll(self.sc.eta_ref(t), self.clock.now() if realtime else t,
                               realtime)
            self.operator.publish(self.link.heartbeat, round(t * 1e3), self.reference(t))

    def vehicle_time(self) -> float | None:
        """The vehicle's clock now (s), from the minimum-RTT TIMESYNC exchange."""
        return self.clock.now()

    def _delay(self, st: msg.State) -> float:
        """Expected time from the state's stamp until a wrench sent now is applied (s)."""
        if self.cfg.predict == "off" or (self.cfg.predict == "auto"
                                         and self.cfg.clock == "lockstep"):
            return 0.0
        if self.cfg.predict not in ("auto", "on"):
            return float(self.cfg.predict) / 1e3
        if (link_delay := self.link.delay(st)) is not None:   # the link knows better
            return min(max(link_delay, 0.0), self.cfg.max_predict)
        vt = self.clock.now()
        if vt is None:
            return 0.0
        delay = vt - st.t_usec / 1e6 + self.clock.rtt / 2 + self.sc.dt / 2
        if not (0.0 <= delay <= self.cfg.max_predict):  # the clock estimate is not credible
            self.stats.delay_estimates_rejected += 1
            self.warn.warn("delay", f"bridge: delay estimate {delay * 1e3:.1f} ms outside "
                           f"[0, {self.cfg.max_predict * 1e3:.0f}] ms; not predicting")
            return 0.0
        return delay

    def _states(self, timeout: float) -> list[msg.State]:
        """The vehicle's states in one datagram (TIMESYNC replies go to the clock); a state
        from another system is ignored, an absurd or malformed one refused and counted."""
        out = []
        for m in self.ep.receive(timeout):
            if m.get_type() == "TIMESYNC":
                self.clock.on_timesync(m)
                continue
            try:
                st = self.link.state(m)
                if st is None:
                    continue
                if (np.abs(st.eta[:3]).max() > MAX_POSITION or np.abs(st.nu[:3]).max() > MAX_SPEED
                        or np.abs(st.nu[3:]).max() > MAX_RATE):
                    raise ValueError(f"state out of any physical range: eta {st.eta}, nu {st.nu}")
                out.append(st)
            except ValueError as exc:
                self.stats.state_rejected_invalid += 1
                self.warn.warn("state", f"bridge: state refused: {exc}")
        return out

    def _guided(self, st: msg.State) -> bytes | None:
        """ardusub-guided: the target at the state's time, for ArduSub's GUIDED to fly, when it
        changed and again each GUIDED_REPEAT_S of vehicle time (None in between: each new
        target restarts GUIDED's path from where the vehicle is, so a 50 Hz stream of the same
        target keeps it from ever getting going). The state is recorded either way."""
        t = st.t_usec / 1e6
        ref = self.reference(t)
        if self.rec is not None:
            self.rec.append(t, st.eta, st.nu, np.zeros(6), np.zeros(6))
        last = self._guided_sent
        if last is not None and np.array_equal(last[1], ref) and 0 <= t - last[0] < (
                GUIDED_REPEAT_S):
            return None
        self._guided_sent = (t, ref.copy())
        return self.ep.codec.pack(self.link.target(st, ref))

    def _compute(self, st: msg.State, delay: float = 0.0) -> bytes | None:
        if self.guided:
            return self._guided(st)
        t = st.t_usec / 1e6
        self._t_now = t
        t0 = time.perf_counter()
        for a, dur, ms in self.cfg.inject_slow_step:
            if a <= t < a + dur:
                time.sleep(ms / 1e3)
        eta, nu = st.eta, st.nu
        if self.operator is not None:
            self.operator.pose = eta            # the pose an offset target is taken from
            if self.operator.target is not None and hasattr(self.ctrl, "target_velocity"):
                self.ctrl.target_velocity = self.operator.velocity   # None: estimated
                self.ctrl.target_time = self.operator.target_time
        if delay > 0:
            self.predict.learn(t, eta, nu, self._applied)
            eta, nu = self.predict(eta, nu, self._applied, delay)
            self.delays.record(delay)
        tau = self.ctrl.step(t + delay, eta, nu, self.reference(t + delay),
                             tau_applied=self._applied)
        self.step_s.record(time.perf_counter() - t0)
        flags = (msg.WRENCH_FALLBACK if self.ctrl.info.fallback else 0) | (
            msg.WRENCH_SATURATED if self.ctrl.info.saturated else 0)
        self.stats.fallbacks += self.ctrl.info.fallback
        self.stats.qp_failures = self.ctrl.qp_failures
        frame = int(round(t / self.sc.Ts))
        m, applied = self.link.command(st, frame, tau, flags)
        self._applied = applied = np.asarray(applied, float)
        if self.rec is not None:
            self.rec.append(t, st.eta, st.nu, tau, applied)
        return self.ep.codec.pack(m)

    def _accept(self, st: msg.State) -> str:
        """Classify a state against the last one: 'new', 'dup', 'stale' (reordered: older by
        less than ``restart_jump``) or 'reset' (time went back further: the plant restarted)."""
        self.stats.states_received += 1
        if self._last_t is not None and st.t_usec == self._last_t:
            self.stats.states_duplicate += 1
            return "dup"
        kind = "new"
        if self._last_t is not None and 0 < self._last_t - st.t_usec <= (
                self.cfg.restart_jump * 1e6):
            self.stats.states_stale += 1
            return "stale"
        if self._last_t is not None and st.t_usec < self._last_t:
            self.stats.plant_resets += 1
            log.warning("bridge: state time went back (%d -> %d us): plant restarted, "
                        "controller reset", self._last_t, st.t_usec)
            if self.ctrl is not None:
                self.ctrl.reset()
            self._applied = np.zeros(6)
            kind = "reset"
        self._last_t = st.t_usec
        return kind

    def run_lockstep(self) -> None:
        while not self.stop:
            self.notify.tick(self.status_line)
            self.ep.heartbeat(self.link.heartbeat)
            self._operator_tick()
            for st in self._states(0.2):
                kind = self._accept(st)
                if kind == "stale":
                    continue
                if kind == "dup":
                    if self._cached is not None:
                        self.ep.send_frame(self._cached)
                        self.stats.cmd_resends += 1
                    continue
                self._cached = self._compute(st)
                self.ep.send_frame(self._cached)
                self.stats.cmds_sent += 1

    def run_realtime(self) -> None:
        Ts_us = round(self.sc.Ts * 1e6)
        newest: msg.State | None = None
        newest_wall = 0.0
        next_us = 0            # the next control instant (vehicle time, us)
        last_compute = None
        while not self.stop:
            self.notify.tick(self.status_line)
            self.ep.heartbeat(self.link.heartbeat)
            self._operator_tick()
            if (req := self.clock.request()) is not None:
                self.ep.send(req)
            for m in self.link.outgoing():
                self.ep.send(m)
            for st in self._states(0.05):
                kind = self._accept(st)
                if kind not in ("new", "reset"):
                    continue
                newest, newest_wall = st, time.monotonic()
                if kind == "reset":
                    next_us = 0
                if st.t_usec < next_us:
                    continue
                now = time.monotonic()
                if last_compute is not None and now - last_compute > 1.5 * self.sc.Ts:
                    self.stats.deadline_misses += 1      # a control period went by unserved
                last_compute = now
                next_us = (st.t_usec // Ts_us + 1) * Ts_us
                delay = self._delay(st)
                vt = self.vehicle_time()
                if vt is not None and vt - st.t_usec / 1e6 > self.sc.Ts:
                    self.stats.stale_ticks += 1
                if (frame := self._compute(st, delay)) is not None:
                    self.ep.send_frame(frame)
                    self.stats.cmds_sent += 1
                if time.monotonic() - now > self.sc.Ts:
                    self.stats.deadline_misses += 1
            if newest is not None and time.monotonic() - newest_wall > self.cfg.state_timeout:
                self.stats.state_timeouts += 1
                self.warn.warn("timeout", f"bridge: no state for {self.cfg.state_timeout} s; "
                               "not commanding")
                newest = None
                last_compute = None

    def run(self) -> dict:
        self.notify.ready(self.status_line())
        if self.cfg.ready_file:   # as READY=1, for orchestrators without systemd
            Path(self.cfg.ready_file).write_text(f"{time.time():.6f}\n")
        try:
            if self.cfg.clock == "lockstep":
                self.run_lockstep()
            else:
                self.run_realtime()
        finally:
            for m in self.link.closing():   # e.g. disarm what we armed
                self.ep.send(m)
            self.notify.stopping(self.status_line())
            out = self.summary()
            write_stats(self.cfg.stats_json, out)
            if self.rec is not None:   # the stream becomes the npz of before
                r = self.rec.close()
                save_npz_atomic(self.cfg.record, **{k: r[k] for k in
                                                    ("t", "eta", "nu", "tau", "applied")})
            self.ep.close()
            if self.operator is not None:
                self.operator.close()
            self.notify.close()
        return out

    def status_line(self) -> str:
        """One line of counters for systemd's STATUS= (``systemctl status``)."""
        st = self.stats
        t = "-" if self._last_t is None else f"{self._last_t / 1e6:.1f}s"
        return (f"{self.cfg.controller} {self.cfg.clock} vehicle t={t}; states "
                f"{st.states_received}, cmds sent {st.cmds_sent}, fallbacks {st.fallbacks}, "
                f"qp failures {st.qp_failures}, deadline misses {st.deadline_misses}, "
                f"state timeouts {st.state_timeouts}, refused {st.state_rejected_invalid} "
                f"invalid / {self.ep.bad_signature} signature, malformed {self.ep.malformed} "
                f"({self.ep.rates()['refused_per_s']:.0f}/s refused)")

    def summary(self) -> dict:
        s = asdict(self.stats)
        s["step_us"] = self.step_s.summary(1e6)
        s["controller"] = self.cfg.controller
        s["autopilot"] = self.cfg.autopilot
        s.update(self.link.counters())
        s["state_rejected_signature"] = self.ep.bad_signature
        s["frames_malformed"] = self.ep.malformed
        s["frames_malformed_by_kind"] = self.ep.malformed_by_kind
        s["frames_wrong_source"] = self.ep.wrong_source
        s["frames_rate_limited"] = self.ep.rate_limited
        s["datagrams_received"] = self.ep.datagrams
        s.update(self.ep.rates())
        s["timesync_samples"] = self.clock.replies
        tr = self.ep.transport
        s["impair_dropped"] = getattr(tr, "dropped", 0) + getattr(tr, "outage_dropped", 0)
        s["impair_sent"] = getattr(tr, "sent", 0)
        if self.operator is not None:
            s.update(self.operator.counters())
        s["predicted_delay_ms"] = self.delays.summary() if len(self.delays) else None
        return s
