"""``auv-hil plant``: the plant, an INS and a MAVLink link, under a lockstep or real-time clock.

Lockstep (deterministic): the plant publishes the INS state of frame k and advances one control
period only when the wrench for frame k arrives. A wrench for an older frame is a duplicate
(counted; the current state is re-sent, as ArduPilot's JSON SITL does); one for a later frame is
a gap ("missed N frames", counted). With nothing for ``resend_timeout`` the last state is re-sent.
A wrench for frame k that the plant refuses (non-finite, beyond its limits) gets the state re-sent
at once; after ``LOCKSTEP_REFUSALS`` such answers the failsafe wrench holds for that period and the
run goes on (a diverging controller ends its run instead of stalling it).
The controller's compute delay is modelled in simulated time (``compute_delay_ms`` rounded to
physics steps): tau_{k-1} is held that long into period k. The sequence of INS samples, the
wire's float32 rounding and the hold are those of ``auv_hil.offline.closed_loop``, so a lockstep
run over
any transport reproduces the in-process result exactly.

Real time: wall-clock paced physics at its rate, INS at its rate, a zero-order hold of the newest
valid wrench (older or repeated ones are stale and ignored), and the failsafe wrench when no
valid command arrived for ``command_timeout`` -- said in the log, counted, and left as soon as
commands return.

With ``profile = "ardusub"`` (real time only) the link is an ArduSub flight controller's:
ATTITUDE + LOCAL_POSITION_NED out, MANUAL_CONTROL in (``plant_sim.link``). Under systemd the loops
report READY, WATCHDOG and STATUS (``auv_hil.service.sdnotify``).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auv_hil.errors import NumericalError
from auv_hil.model.dynamics import Model
from auv_hil.model.kinematics import Rzyx
from auv_hil.model.vehicle import load_vehicle
from auv_hil.service.histogram import DurationHistogram
from auv_hil.service.runtime import StopFlag, write_stats
from auv_hil.service.sdnotify import Notifier
from auv_hil.sim.plant import INS, Plant, hold_and_step
from plant_sim.config import PlantConfig
from plant_sim.link import Command, PlantLink
from plant_sim.record import Trajectory

log = logging.getLogger("auv_hil.sim.plant")
# Lockstep: refused answers to one frame (non-finite, beyond the limits) after which the plant
# applies its failsafe wrench for that period and goes on, rather than wait for ever.
LOCKSTEP_REFUSALS = 3
# Failsafe periods kept for the stats (the newest; all of them are counted): a unit that runs
# for weeks must not keep a list that grows with every outage.
MAX_FAILSAFE_PERIODS = 100


class _Held:
    """The wrench being held (zero-order hold of the newest valid command) and when it came."""

    def __init__(self, tau: np.ndarray) -> None:
        self.tau, self.t_usec = tau, -1
        self.wall = time.monotonic()   # monotonic time it arrived
        self.sim_s = 0.0               # its arrival on the simulation clock (s)

    def take(self, c: Command, sim_s: float) -> None:
        self.tau, self.t_usec = c.tau, c.t_usec
        self.wall, self.sim_s = time.monotonic(), sim_s


@dataclass
class _Lockstep:
    """Where a lockstep run is: the frame k waited for, its measurement and when it was sent
    (monotonic s), the refusals of it so far, and the wrench applied over the last period."""

    k: int
    meas: np.ndarray
    applied: np.ndarray
    sent_at: float = -1e9
    refusals: int = 0


class PlantService:
    def __init__(self, cfg: PlantConfig, stop: StopFlag | None = None,
                 notifier: Notifier | None = None) -> None:
        cfg.validate()
        self.cfg = cfg
        self.sc = cfg.run_scenario()
        self.model = Model.from_vehicle(load_vehicle(self.sc.vehicle))
        self.plant = Plant.for_scenario(self.sc, self.model, cfg.kernels)
        self.ins = INS.for_scenario(self.sc)
        self.link = PlantLink(cfg, self.sc.ins_sigma if self.sc.ins_noise else np.zeros(12))
        self.stop = stop if stop is not None else StopFlag()
        self.notify = notifier if notifier is not None else Notifier()
        self.failsafe = False
        self.failure: str | None = None   # why the run ended early (a numerical failure)
        self.delay_steps = int(round(cfg.compute_delay_ms / 1e3 / self.sc.dt))
        self.trajectory = Trajectory(cfg.record, self.sc.n_control, self.sc.Ts)
        # bounded whatever the run's length (a streaming histogram each, s)
        self.latencies = DurationHistogram()     # stamp of the state -> wrench applied
        self.rx_latencies = DurationHistogram()  # stamp of the state -> wrench received
        # the last MAX_FAILSAFE_PERIODS periods (their count is link.stats.failsafe_events)
        self.failsafe_periods: deque[dict] = deque(maxlen=MAX_FAILSAFE_PERIODS)
        self.frames_done = 0
        self.wall_s = 0.0
        self._t_first: float | None = None   # wall time the controller first answered
        self._t_last: float | None = None
        # load the compiled kernel before the clock starts
        Plant.for_scenario(self.sc, self.model, cfg.kernels).step(np.zeros(6), 1)

    # -- helpers ------------------------------------------------------------------------------
    def _record(self, k: int) -> None:
        self.trajectory.state(k, self.plant.x, self.sc.eta_ref(k * self.sc.Ts))

    def _gcs(self) -> None:
        x = self.plant.x
        self.link.send_gcs(self.plant.t, x[:6], x[6:], Rzyx(*x[3:6]))

    # -- lockstep -----------------------------------------------------------------------------
    def run_lockstep(self) -> None:
        """Frame by frame: the state of frame k out, the wrench for frame k in, one period on."""
        n, link = self.sc.n_control, self.link
        ls = _Lockstep(0, self.ins.measure(self.plant.x), np.zeros(6))
        self._record(0)
        while ls.k < n and not self.stop:
            self.notify.tick(self.status_line)
            link.send_heartbeat()
            if not self._lockstep_resend(ls):
                continue
            wait = max(0.0, ls.sent_at + self.cfg.resend_timeout - time.monotonic())
            for c in link.poll(wait, ls.k * self.sc.Ts):
                self._lockstep_take(ls, c)
        self.frames_done = ls.k
        self._t_last = time.monotonic()

    def _lockstep_send(self, ls: _Lockstep, resend: bool = False) -> None:
        self.link.send_state(ls.k * self.sc.Ts, ls.meas, resend=resend)
        ls.sent_at = time.monotonic()

    def _lockstep_resend(self, ls: _Lockstep) -> bool:
        """Send frame k's state if nothing came for ``resend_timeout``; False while no
        controller has written to us yet (UDP), after a short wait for one."""
        if time.monotonic() - ls.sent_at < self.cfg.resend_timeout:
            return True
        if not self.link.has_peer:
            self.link.poll(0.1)
            return False
        self._lockstep_send(ls, resend=ls.sent_at > -1e9)
        return True

    def _lockstep_take(self, ls: _Lockstep, c: Command) -> None:
        """One wrench: frame k's advances the plant (or is refused); an older one is a
        duplicate, a later one a gap."""
        link, k = self.link, ls.k
        if c.frame == k and c.t_usec == round(k * self.sc.Ts * 1e6):
            if self._t_first is None:
                self._t_first = time.monotonic()
            tau = self._lockstep_wrench(ls, c)
            if tau is not None:
                self._lockstep_advance(ls, tau)
        elif c.frame < k:
            link.stats.cmds_duplicate += 1
            link.warn.warn("dup", f"plant: duplicate wrench for frame {c.frame} "
                           f"(at frame {k}); re-sending state")
            self._lockstep_send(ls, resend=True)
        else:
            link.stats.frames_gap += c.frame - k
            link.warn.warn("gap", f"plant: missed {c.frame - k} input frame(s) "
                           f"(got {c.frame}, at {k})")

    def _lockstep_wrench(self, ls: _Lockstep, c: Command) -> np.ndarray | None:
        """The wrench to apply for frame k: the command's, or after ``LOCKSTEP_REFUSALS``
        refused answers the failsafe wrench; None when the state was asked for again."""
        link = self.link
        if not c.refused:
            link.stats.cmds_accepted += 1
            ls.refusals = 0
            return c.tau
        ls.refusals += 1
        if ls.refusals < LOCKSTEP_REFUSALS:   # ask again at once
            self._lockstep_send(ls, resend=True)
            return None
        # the controller insists: the vehicle never applies such a wrench, its failsafe
        # holds for the period instead
        link.stats.failsafe_events += 1
        link.stats.failsafe_s += self.sc.Ts
        link.warn.warn("failsafe", f"plant: the wrench for frame {ls.k} was refused "
                       f"{ls.refusals} times: failsafe wrench for that period")
        ls.refusals = 0
        return np.array(self.cfg.failsafe_wrench, float)

    def _lockstep_advance(self, ls: _Lockstep, tau: np.ndarray) -> None:
        """Apply frame k's wrench over one period (after the modelled compute delay), record,
        and send frame k + 1's state."""
        sc = self.sc
        hold_and_step(self.plant, ls.applied, tau, sc.substeps, self.delay_steps)
        self.trajectory.wrench(tau)
        ls.applied = tau
        self.latencies.record(self.delay_steps * sc.dt)
        ls.k += 1
        self._record(ls.k)
        if ls.k % max(1, int(round(1.0 / (self.cfg.gcs_rate_hz * sc.Ts)))) == 0:
            self._gcs()
        if ls.k < sc.n_control:
            ls.meas = self.ins.measure(self.plant.x)
            self._lockstep_send(ls)

    # -- real time ----------------------------------------------------------------------------
    def _wait_for_controller(self) -> Command | None:
        """Hold at t = 0, sending the state at the INS rate (not once per datagram that comes
        in), until the controller answers; its first command, or None if stopped first."""
        link = self.link
        period = 1.0 / self.sc.ins_rate_hz
        sent = 0.0   # monotonic time of the last state sent (0: none yet)
        while not self.stop:
            self.notify.tick(self.status_line)
            link.send_heartbeat()
            now = time.monotonic()
            if link.has_peer and (sent == 0.0 or now - sent >= period):
                link.send_state(0.0, self.ins.measure(self.plant.x))
                sent = now
            wait = sent + period - time.monotonic() if sent > 0 else period
            cmds = [c for c in link.poll(max(0.0, wait)) if not c.refused]
            if cmds:
                link.stats.cmds_accepted += len(cmds)
                return cmds[-1]
        return None

    def _receive_until(self, due: float, t0: float, s: int, held: _Held) -> None:
        """Take commands until the monotonic time ``due``: the newest valid one is held
        (older or repeated ones are stale or duplicates, counted); at physics step s. Latency
        samples are taken from accepted commands only."""
        link, dt = self.link, self.sc.dt
        while (now := time.monotonic()) < due:
            for c in link.poll(due - now, lambda: time.monotonic() - t0):
                if c.refused:
                    continue
                if c.t_usec > held.t_usec:
                    held.take(c, time.monotonic() - t0)
                    link.stats.cmds_accepted += 1
                    if c.stamped:  # over accepted commands only: a replayed one is no sample
                        self.rx_latencies.record(held.sim_s - c.t_usec / 1e6)
                        # applied at the next physics step, at sim time s * dt
                        self.latencies.record(max(0.0, s * dt - c.t_usec / 1e6))
                elif c.t_usec == held.t_usec:
                    link.stats.cmds_duplicate += 1
                else:
                    link.stats.cmds_stale += 1

    def _failsafe_update(self, t: float, silent_for: float, last_cmd_s: float) -> None:
        """Enter the failsafe after ``command_timeout`` s without a valid command, leave it as
        soon as one comes; said in the log and recorded as a period."""
        silent = silent_for > self.cfg.command_timeout
        if silent and not self.failsafe:
            self.failsafe = True
            self.link.stats.failsafe_events += 1
            self.failsafe_periods.append({"enter_s": t, "last_cmd_s": last_cmd_s,
                                          "exit_s": None})
            log.warning("plant: no valid command for %.2f s at t = %.2f s: failsafe wrench",
                        self.cfg.command_timeout, t)
        elif not silent and self.failsafe:
            self.failsafe = False
            self.failsafe_periods[-1]["exit_s"] = t
            log.warning("plant: commands are back at t = %.2f s: leaving failsafe", t)

    def run_realtime(self) -> None:
        sc, link, cfg = self.sc, self.link, self.cfg
        dt = sc.dt
        n_steps = sc.n_control * sc.substeps
        ins_every = max(1, int(round(sc.physics_rate_hz / sc.ins_rate_hz)))
        gcs_every = max(1, int(round(sc.physics_rate_hz / cfg.gcs_rate_hz)))
        failsafe_tau = np.array(cfg.failsafe_wrench, float)
        held = _Held(failsafe_tau)
        first = self._wait_for_controller() if cfg.wait_for_controller else None
        if first is not None:
            held.take(first, 0.0)
        t0 = self._t_first = time.monotonic()
        held.wall = t0
        if cfg.ready_file:  # the clock runs: orchestrators may start measuring
            Path(cfg.ready_file).write_text(f"{time.time():.6f}\n")
        s = 0
        while s < n_steps and not self.stop:
            self.notify.tick(self.status_line)
            self._receive_until(t0 + s * dt, t0, s, held)
            if self.stop:
                break
            link.send_heartbeat()
            t = s * dt
            if s % ins_every == 0:
                link.send_state(t, self.ins.measure(self.plant.x))
            if s % gcs_every == 0:
                self._gcs()
            self._failsafe_update(t, time.monotonic() - held.wall, held.sim_s)
            applied = failsafe_tau if self.failsafe else held.tau
            link.stats.failsafe_s += dt if self.failsafe else 0.0
            if s % sc.substeps == 0:
                self._record(s // sc.substeps)
                self.trajectory.wrench(applied)
            self.plant.step(applied)
            s += 1
        self._t_last = time.monotonic()
        self.frames_done = s // sc.substeps
        self._record(self.frames_done)

    # -- run ----------------------------------------------------------------------------------
    def run(self) -> dict:
        t0 = time.monotonic()
        self.notify.ready(self.status_line())
        try:
            try:
                if self.cfg.clock == "lockstep":
                    self.run_lockstep()
                else:
                    self.run_realtime()
            except NumericalError as exc:   # the vehicle cannot be integrated any further
                self.failure = str(exc)
                self.frames_done = int(self.plant.t / self.sc.Ts + 1e-9)
                log.error("plant: %s: the run ends at t = %.2f s", exc, self.plant.t)
        finally:
            self.wall_s = time.monotonic() - t0
            self.notify.stopping(self.status_line())
            stats = self.stats()
            write_stats(self.cfg.stats_json, stats)
            self.trajectory.finish(self.frames_done)
            self.link.close()
            self.notify.close()
        return stats

    def status_line(self) -> str:
        """One line of counters for systemd's STATUS= (``systemctl status``)."""
        st, ep = self.link.stats, self.link.endpoint
        return (f"{self.cfg.clock} t={self.plant.t:.1f}s{' FAILSAFE' if self.failsafe else ''}; "
                f"states {st.state_msgs_sent}, cmds accepted {st.cmds_accepted}, refused "
                f"{self.link.rejected_invalid} invalid / {ep.bad_signature} signature, "
                f"stale {st.cmds_stale}, malformed {ep.malformed} "
                f"({ep.rates()['refused_per_s']:.0f}/s refused), failsafes {st.failsafe_events}")

    def stats(self) -> dict:
        """Counters and timing. ``wall_s`` is the whole run; ``loop_wall_s`` runs while the
        simulation clock does (peer start-up and the wait for the controller excluded): in
        lockstep from the controller's first answer to the last frame, in real time from the
        clock's start to the last physics step. The real-time factor is simulated time over
        it."""
        sim = self.frames_done * self.sc.Ts
        out = self.link.as_dict()
        loop = self.wall_s
        if self._t_first is not None and self._t_last:
            loop = self._t_last - self._t_first
            if self.cfg.clock == "lockstep":
                sim = max(self.frames_done - 1, 0) * self.sc.Ts
        out.update({"clock": self.cfg.clock, "frames": self.frames_done, "sim_s": sim,
                    "wall_s": self.wall_s, "loop_wall_s": loop,
                    "real_time_factor": sim / loop if loop > 0 else None,
                    "latency_ms": self.latencies.summary(),
                    "rx_latency_ms": self.rx_latencies.summary(),
                    "failsafe_periods": list(self.failsafe_periods), "plant_failure": self.failure,
                    "surface_s": self.plant.surface_s, "broach_z": self.plant.broach_z})
        return out
