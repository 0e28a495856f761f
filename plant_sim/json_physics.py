"""``auv-hil plant --profile ardupilot-json``: the plant as ArduPilot's external physics.

ArduSub's SITL (``--model JSON``) sends a servo packet per physics frame and waits for the state
(``plant_sim.json_protocol``): this loop is lockstep on its frame counter at its frame rate
(1200 Hz for Sub). Per frame: the thrusters' PWM -> thrust -> tau (``auv_hil.model.thrusters``),
one step of the project's one RK4 on the unit-quaternion plant (``auv_hil.sim.integrator``: the
model with its linear damping, under the scenario's current), and the reply with ArduPilot's
sensors (``plant_sim.json_kernel``). One rule each:

* a packet that is short, has a bad magic, a zero frame rate or a thruster pulse outside the
  curve's range is refused, counted by kind (``refused_by_kind``), logged (rate-limited) and not
  answered; the next good one is served;
* the same frame_count again is a re-send: the last reply goes out again, nothing is stepped;
* a frame_count ahead by more than one is a gap ("missed N input frames", counted): the physics
  catches up by as many steps;
* a frame_count that goes back is a firmware restart: the vehicle is put back where the
  scenario starts and moored again.

Mooring: until ``release`` ("thrust": the first frame with a thruster outside its dead band, i.e.
when the autopilot first drives it after arming; "start": at once; "never": a bench test, the
thrusters run in the air) the vehicle is held still at
the scenario's initial pose, as on a cradle while the firmware boots and its estimator converges.
The firmware's NED frame is the scenario's moved down by ``home_depth`` (its home is the sea
surface, where its pressure sensor reads zero depth): the physics' free surface is there, at
scenario z = -home_depth, and the depth reported is never above it (``surface_s`` counts the
time the hull broke it).
The scenario's clock (reference, current, the recorded truth) starts at the release and the run
ends ``duration`` later: the truth is recorded at every control instant (``--record``), the stats
written, and the process exits 0. With ``--gcs`` the truth also streams as ODOMETRY (with
ATTITUDE_QUATERNION and LOCAL_POSITION_NED) to a ground station.
"""

from __future__ import annotations

import gc
import logging
import math
import socket
import time
from pathlib import Path

import numpy as np

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.link.records import RateLimitedLog, Tlog
from auv_hil.link.transport.base import parse_url
from auv_hil.link.transport.udp import UdpSender
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.codec import Codec
from auv_hil.model.dynamics import Model
from auv_hil.model.kinematics import Rquat
from auv_hil.model.rk4 import euler_state, quat_state
from auv_hil.model.vehicle import require_thrusters
from auv_hil.service.histogram import DurationHistogram
from auv_hil.service.runtime import StopFlag, write_stats
from auv_hil.service.sdnotify import Notifier
from auv_hil.sim.integrator import QuatRK4
from plant_sim.config import PlantConfig
from plant_sim.json_frame import (
    KINDS,
    OK,
    PART_START,
    PART_TEXT,
    REPLY_BYTES,
    decode,
    encode,
    serve,
)
from plant_sim.json_kernel import SENSORS, sensors, still_sensors
from plant_sim.json_loop import HANDED_BACK, HIST_US, RX_BYTES, prepare_socket, run_frames, sender
from plant_sim.json_protocol import BadPacket, check_pwm, encode_reply, encode_servo, parse_servo
from plant_sim.nav_link import NavLink
from plant_sim.record import Trajectory

log = logging.getLogger("plant_sim.json")
MAX_DATAGRAM = 2048


def _why(data: bytes, status: int, n: int, lo: float, hi: float) -> BadPacket:
    """Why the compiled check refused ``data`` (status ``status``), in the Python parser's words
    (its kind and text)."""
    try:
        check_pwm(parse_servo(data), n, lo, hi)
    except BadPacket as exc:
        return exc
    return BadPacket(KINDS[status], "refused by the compiled check")   # the two disagree


class JsonPhysicsService:
    """The lockstep loop on SITL's frames (see the module docstring)."""

    def __init__(self, cfg: PlantConfig, stop: StopFlag | None = None,
                 notifier: Notifier | None = None) -> None:
        cfg.validate()
        self.cfg = cfg
        self.sc = cfg.run_scenario()
        veh = require_thrusters(self.sc.vehicle)
        self.th = veh.thrusters
        self.model = Model.from_vehicle(veh)
        # the sea surface is the firmware's home altitude: scenario z = -home_depth
        self.rk4 = QuatRK4(self.model, self.sc.current, cfg.kernels, -cfg.home_depth)
        self.broach_z = self.rk4.broach_z
        self.surface_s = 0.0
        self._lo = self.th.pwm_neutral - self.th.pwm_half_range
        self._hi = self.th.pwm_neutral + self.th.pwm_half_range
        self.s0 = quat_state(np.concatenate((self.sc.eta0, self.sc.nu0)))
        self._home = np.array([0.0, 0.0, cfg.home_depth])   # scenario frame -> firmware's NED
        self.stop = stop if stop is not None else StopFlag()
        self.notify = notifier if notifier is not None else Notifier()
        self.warn = RateLimitedLog()
        _, host, port = parse_url(cfg.listen)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"{cfg.listen}: cannot bind: {exc}") from None
        self.gcs = UdpSender(cfg.gcs) if cfg.gcs else None
        # --nav-out: the companion's DVL and dock fix to the firmware (plant_sim.nav_link)
        # the fix is relative to the firmware's local frame: x, y from the start, z the depth
        # below the surface (its estimator origin is at sea level, and its depth reads from it)
        local = [self.sc.eta0[0], self.sc.eta0[1], -cfg.home_depth]
        self.nav = (NavLink(cfg.nav_out, self.sc.navigation, self.sc.seed, local,
                            cfg.nav_origin) if cfg.nav_out else None)
        self.codec = Codec(cfg.sysid, cfg.compid)
        self.tlog = Tlog(cfg.tlog)
        # --record, streamed; sitl_t: the firmware's clock at each instant (s)
        self.trajectory = Trajectory(cfg.record, self.sc.n_control, self.sc.Ts, {"sitl_t": 1})
        self.counts = {"packets": 0, "frames": 0, "resends": 0, "frames_gap": 0,
                       "restarts": 0, "refused": 0, "gcs_msgs_sent": 0}
        self.refused_by_kind: dict[str, int] = {}
        self.frame_s = DurationHistogram()   # to serve one frame (bounded, s)
        self.frame_rate: int | None = None
        self.wall_s = 0.0
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._gcs_hb = -1e9            # firmware time of the last heartbeat to the GCS
        self._sens = np.empty(SENSORS)
        # the compiled frame (plant_sim.json_frame) unless the numpy reference was asked for
        self._fast = cfg.kernels == "compiled"
        self._n_thr = self.th.n
        self._pwm = np.zeros(self.th.n, np.int64)
        self._thr = np.array([self.th.pwm_neutral, self.th.pwm_half_range, self.th.deadband,
                              self.th.max_thrust, float(self.th.curve == "quadratic")])
        self._tau = np.zeros(6)
        self._buf = np.empty(REPLY_BYTES, np.uint8)
        self._restart()
        # compile (or load) the kernels before the firmware's clock starts
        s1, _ = self.rk4.steps(self.s0, np.zeros(6), 0.0, 1e-3, 1)
        sensors(self.s0, s1, 1e-3, self._sens)
        self._loop = {"rx": np.zeros(RX_BYTES, np.uint8), "addr": np.zeros(16, np.uint8),
                      "addrlen": np.zeros(1, np.uint32), "ts": np.zeros(2, np.int64),
                      "st": np.zeros(8, np.int64), "hist": np.zeros(HIST_US, np.int64)}
        if self._fast:
            self._warm_up()

    # -- state --------------------------------------------------------------------------------
    def _warm_up(self) -> None:
        """Load the compiled frame's kernels (a frame computed and thrown away)."""
        decode(encode_servo(1200, 1, [1500] * self.th.n), self.th.n, self._lo, self._hi,
               self._pwm)
        serve(1, 1200, 1, self._pwm, self._thr, self.th.A, self.rk4._p, self.rk4._c,
              self.s0, 0.0, self.broach_z, self._home, np.empty(13), np.empty(SENSORS),
              np.empty(6), PART_TEXT, PART_START, self._buf)
        encode(1, 1200, self.sens, self._home, PART_TEXT, PART_START, self._buf)
        L = self._loop
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as idle:   # nothing comes
            idle.bind(("127.0.0.1", 0))
            prepare_socket(idle, 0.001)
            run_frames(idle.fileno(), L["rx"], L["addr"], L["addrlen"], L["ts"], self._n_thr,
                       self._lo, self._hi, self._pwm, self._thr, self.th.A, self.rk4._p,
                       self.rk4._c, self.s0.copy(), np.empty(13), self.broach_z, self._home,
                       np.empty(SENSORS), np.empty(6), PART_TEXT, PART_START, self._buf,
                       L["st"].copy(), L["hist"])

    def _restart(self) -> None:
        """Back to the scenario's start, moored, waiting for the firmware's first frame."""
        self.s = self.s0.copy()
        self._s_next = self.s0.copy()
        self.last_fc: int | None = None
        self.last_reply: bytes | None = None
        self.moored = True
        self.release_fc: int | None = None
        self.k = 0                       # control instants recorded so far
        self._t_record = 0.0             # scenario s of the next (k * Ts)
        self.tau = np.zeros(6)
        self.sens = still_sensors(self.s)
        self._gcs_next = 0.0
        self.trajectory.restart()
        self.surface_s = 0.0

    @property
    def x(self) -> np.ndarray:
        """The true state [eta; nu] (scenario NED m, zyx Euler rad; body FRD m/s, rad/s)."""
        return euler_state(self.s)

    @property
    def done(self) -> bool:
        return self.k > self.sc.n_control

    def scenario_time(self, fc: int, rate: int) -> float | None:
        return None if self.release_fc is None else (fc - self.release_fc) / rate

    # -- one frame ----------------------------------------------------------------------------
    def _refuse(self, exc: BadPacket) -> None:
        self.counts["refused"] += 1
        self.refused_by_kind[exc.kind] = self.refused_by_kind.get(exc.kind, 0) + 1
        self.warn.warn(exc.kind, f"plant: servo packet refused ({exc.kind}): {exc}")

    def handle(self, data: bytes) -> bytes | None:
        """The reply to one datagram, or None if it was refused (counted)."""
        self.counts["packets"] += 1
        if self._fast:
            status, rate, fc = decode(data, self._n_thr, self._lo, self._hi, self._pwm)
            if status != OK:
                self._refuse(_why(data, status, self.th.n, self._lo, self._hi))
                return None
            pwm = self._pwm
        else:
            try:
                pkt = parse_servo(data)
                check_pwm(pkt, self.th.n, self._lo, self._hi)
            except BadPacket as exc:
                self._refuse(exc)
                return None
            fc, rate, pwm = pkt.frame_count, pkt.frame_rate, pkt.pwm[:self.th.n]
        if self.last_fc is not None and fc < self.last_fc:
            self.counts["restarts"] += 1
            log.warning("plant: frame count went back (%d -> %d): the firmware restarted; "
                        "the vehicle is back at the start, moored", self.last_fc, fc)
            self._restart()
        if self.last_fc is not None and fc == self.last_fc and self.last_reply is not None:
            self.counts["resends"] += 1
            return self.last_reply
        steps = 1 if self.last_fc is None else fc - self.last_fc
        if steps > 1:
            self.counts["frames_gap"] += steps - 1
            self.warn.warn("gap", f"plant: missed {steps - 1} input frame(s) (got {fc}, "
                           f"after {self.last_fc})")
        self.last_fc = fc
        self.frame_rate = rate
        self.last_reply = self._step(fc, rate, pwm, steps)
        if self.nav is not None:
            self.nav.tick(fc / rate, lambda: self.x)
        return self.last_reply

    def _reply(self, fc: int, rate: int) -> bytes:
        """The reply of frame fc with the present state and sensors."""
        pos = self.s[:3] + self._home
        pos[2] = max(pos[2], 0.0)   # the pressure sensor at the surface: 1 atm, never less
        if not self._fast:
            return encode_reply(fc / rate, self.sens, pos)
        return self._buf[:encode(fc, rate, self.sens, pos, PART_TEXT, PART_START,
                                 self._buf)].tobytes()

    def _step(self, fc: int, rate: int, pwm, steps: int) -> bytes:
        """Step the vehicle to frame fc (``steps`` frames of 1/rate s) under the pulses ``pwm``
        (us); the reply."""
        th = self.th
        if self.moored:
            if self.cfg.release == "never" or (self.cfg.release == "thrust" and not any(
                    p and abs(p - th.pwm_neutral) >= th.deadband for p in pwm[:th.n])):
                return self._reply(fc, rate)
            self.moored = False
            self.release_fc = fc - 1   # the frame before: scenario t = 0
            log.warning("plant: released at firmware frame %d (%.3f s): the scenario starts",
                        self.release_fc, self.release_fc / rate)
            self._record(0, fc - 1, rate)
        dt = 1.0 / rate
        t0 = self.scenario_time(fc, rate) - steps * dt
        if self._fast:
            done, surfaced, nb = serve(fc, rate, steps, pwm, self._thr, self.th.A,
                                       self.rk4._p, self.rk4._c, self.s, t0, self.broach_z,
                                       self._home, self._s_next, self._sens, self._tau,
                                       PART_TEXT, PART_START, self._buf)
            self.tau = self._tau
            self.counts["frames"] += done
            self.surface_s += surfaced * dt
            self.s, self._s_next = self._s_next, self.s
            if done != steps:
                raise ServiceError(f"plant: the state became non-finite at scenario "
                                   f"t = {t0 + done * dt:.3f} s: {self.x!r}")
            reply = self._buf[:nb].tobytes()
        else:
            self.tau = th.wrench(pwm)
            for i in range(steps):
                t = t0 + i * dt
                s1, done = self.rk4.steps(self.s, self.tau, t, dt, 1)
                if not done:
                    raise ServiceError(f"plant: the state became non-finite at scenario "
                                       f"t = {t:.3f} s: {self.x!r}")
                sensors(self.s, s1, dt, self._sens)
                self.s = s1
                if s1[2] < self.broach_z:
                    self.surface_s += dt
                self.counts["frames"] += 1
        self.sens = self._sens
        if not self._fast:
            reply = self._reply(fc, rate)
        t = (fc - self.release_fc) / rate
        if t >= self._t_record - 0.5 / rate:
            while not self.done and t >= self.k * self.sc.Ts - 0.5 / rate:
                self._record(self.k, fc, rate)
            self._t_record = self.k * self.sc.Ts
        if self.gcs is not None and t >= self._gcs_next:
            self._gcs_next = t + 1.0 / self.cfg.gcs_rate_hz
            self._send_truth(fc / rate)
        return reply

    def _record(self, k: int, fc: int, rate: int) -> None:
        self.trajectory.state(k, self.x, self.sc.eta_ref(k * self.sc.Ts))
        self.trajectory.wrench(self.tau, fc / rate)
        self.k = k + 1

    def _send_truth(self, t_sitl: float) -> None:
        eta, nu = self.x[:6], self.x[6:]
        out = [msg.odometry(round(t_sitl * 1e6), eta, nu, np.zeros(12)),
               *msg.gcs_messages(round(t_sitl * 1e3), eta, nu, Rquat(self.s[3:7]))]
        if t_sitl - self._gcs_hb >= 1.0 or t_sitl < self._gcs_hb:
            out.insert(0, msg.heartbeat(d.MAV_TYPE_SUBMARINE))
            self._gcs_hb = t_sitl
        for m in out:
            frame = self.codec.pack(m)
            self.tlog.write(frame)
            self.gcs.send(frame)
            self.counts["gcs_msgs_sent"] += 1

    # -- run ----------------------------------------------------------------------------------
    def run(self) -> dict:
        t0 = time.monotonic()
        self.notify.ready(self.status_line())
        if self.cfg.ready_file:
            Path(self.cfg.ready_file).write_text(f"{time.time():.6f}\n")
        gc_was = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()    # no reference cycles are made per frame; a gen-2 pass is a stall
        try:
            if self._fast:
                self._serve_compiled()
            else:
                self._serve()
            self._t_last = time.monotonic()
        finally:
            if gc_was:
                gc.enable()
            gc.unfreeze()
            self.wall_s = time.monotonic() - t0
            self.notify.stopping(self.status_line())
            stats = self.stats()
            write_stats(self.cfg.stats_json, stats)
            self.trajectory.finish(max(self.k - 1, 0))
            self.close()
        return stats

    def _serve(self) -> None:
        """The loop in Python (the numpy reference): every datagram through ``handle``."""
        recv = self.sock.recvfrom
        self.sock.settimeout(0.2)
        while not self.stop and not self.done:
            self.notify.tick(self.status_line)
            try:
                data, addr = recv(MAX_DATAGRAM)
            except TimeoutError:
                continue
            self._answer(data, addr)

    def _answer(self, data: bytes, addr) -> None:
        t1 = time.perf_counter()
        reply = self.handle(data)
        if reply is not None:
            self.sock.sendto(reply, addr)
            if self._t_first is None and not self.moored:
                self._t_first = time.monotonic()
            self.frame_s.record(time.perf_counter() - t1)

    def _serve_compiled(self) -> None:
        """The loop with its plain frames compiled (``plant_sim.json_loop``): whatever the
        compiled loop hands back goes through ``handle`` here, with every rule."""
        prepare_socket(self.sock, 0.2)
        L = self._loop
        st = L["st"]
        while not self.stop and not self.done:
            self.notify.tick(self.status_line)
            rate = self.frame_rate or 0
            st[0] = -2 if self.last_fc is None else self.last_fc
            st[1] = rate
            if self.moored or not rate:
                st[2], st[3] = 0, -1                     # every frame to handle()
            else:
                st[2] = self.release_fc
                limit = self._t_record - 0.5 / rate
                if self.gcs is not None:
                    limit = min(limit, self._gcs_next)
                st[3] = self.release_fc + math.floor(limit * rate) - 2
                if self.nav is not None:   # the frame a DVL reading or fix is due at: here
                    due = self.nav.next_due()
                    st[3] = -1 if due is None else min(st[3], math.ceil(due * rate) - 2)
            st[4] = st[5] = 0
            why = run_frames(self.sock.fileno(), L["rx"], L["addr"], L["addrlen"], L["ts"],
                             self._n_thr, self._lo, self._hi, self._pwm, self._thr, self.th.A,
                             self.rk4._p, self.rk4._c, self.s, self._s_next, self.broach_z,
                             self._home, self._sens, self._tau, PART_TEXT, PART_START,
                             self._buf, st, L["hist"])
            if st[4]:
                n = int(st[4])
                self.counts["packets"] += n
                self.counts["frames"] += n
                self.surface_s += int(st[5]) / rate
                self.last_fc = int(st[0])
                self.last_reply = self._buf[:st[6]].tobytes()
                self.tau, self.sens = self._tau, self._sens
                self._fold_hist()
            if why == HANDED_BACK:
                self._answer(L["rx"][:st[7]].tobytes(), sender(L["addr"]))

    def _fold_hist(self) -> None:
        hist = self._loop["hist"]
        for us in np.flatnonzero(hist):
            self.frame_s.record_n((us + 0.5) * 1e-6, int(hist[us]))
        hist[:] = 0

    def close(self) -> None:
        self.sock.close()
        if self.gcs is not None:
            self.gcs.close()
        if self.nav is not None:
            self.nav.close()
        self.tlog.close()
        self.notify.close()

    def status_line(self) -> str:
        c = self.counts
        t = self.scenario_time(self.last_fc or 0, self.frame_rate or 1)
        return (f"ardupilot-json {'moored' if self.moored else f't={t:.1f}s'}; frames "
                f"{c['frames']}, packets {c['packets']}, refused {c['refused']}, re-sends "
                f"{c['resends']}, gaps {c['frames_gap']}, restarts {c['restarts']}")

    def stats(self) -> dict:
        """Counters and timing. ``real_time_factor`` is firmware time over wall time from the
        release to the end (the speed-up the loop kept); ``frame_us`` the time to serve one
        frame (parse, step, reply), median and p99."""
        rate = self.frame_rate or 0
        sim = (self.last_fc - self.release_fc) / rate if self.release_fc is not None and rate \
            else 0.0
        loop = (self._t_last - self._t_first) if self._t_first and self._t_last else 0.0
        return {"profile": "ardupilot-json", **self.counts,
                "refused_by_kind": dict(self.refused_by_kind), "frame_rate": rate,
                "released_at_s": (self.release_fc / rate if self.release_fc is not None
                                  and rate else None),
                "sim_s": sim, "frames_recorded": max(self.k - 1, 0), "wall_s": self.wall_s,
                "surface_s": self.surface_s, "broach_z": self.broach_z,
                "loop_wall_s": loop, "real_time_factor": sim / loop if loop > 0 else None,
                "frame_us": self.frame_s.summary(1e6),
                "nav": None if self.nav is None else dict(self.nav.counts)}
