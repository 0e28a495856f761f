"""Fuzz harness: a seeded mutator over real frames, thrown at a running plant and a running bridge.

Cases (each one UDP datagram): random bytes; a valid frame truncated; bit flips; a corrupted CRC;
a wrong length byte; an unknown message id; valid frames whose fields are NaN or infinite; wrenches
beyond the vehicle's limits; wrong target ids; old frames replayed (duplicates, reordering, time
going backwards); several frames in one datagram. The services must keep running, count what they
refused, and never apply or publish a non-finite value.

With ``profile="ardusub"`` the same harness speaks the ArduSub link: MANUAL_CONTROL to a plant
with ``--profile ardusub`` (axes beyond their ranges, the INT16_MAX "invalid" marker, wrong
targets), and ATTITUDE + LOCAL_POSITION_NED to a bridge with ``--autopilot ardusub``; both run in
real time there.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, hello_plant, service_cmd, service_env
from auv_hil.link import ardusub as ardusub_state
from auv_hil.link.wire import ardusub
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec
from auv_hil.service.progress import bar

if TYPE_CHECKING:
    from tqdm import tqdm

KINDS = ("random", "truncate", "bitflip", "crc", "length", "unknown_id", "nonfinite", "range",
         "target", "replay", "multi")


class Mutator:
    """Seeded generator of hostile datagrams built around valid frames from ``make_valid``."""

    def __init__(self, seed: int, make_valid) -> None:
        self.rng = np.random.default_rng(seed)
        self.make_valid = make_valid   # (rng, kind) -> bytes of a valid frame
        self.history: list[bytes] = []
        self.counts = dict.fromkeys(KINDS, 0)

    def case(self) -> bytes:
        rng = self.rng
        kind = KINDS[int(rng.integers(len(KINDS)))]
        self.counts[kind] += 1
        if kind == "random":
            return rng.bytes(int(rng.integers(0, 300)))
        if kind == "replay" and self.history:
            return self.history[int(rng.integers(len(self.history)))]
        good = bytearray(self.make_valid(rng, kind))
        if kind in ("nonfinite", "range", "target", "replay"):
            out = bytes(good)
        elif kind == "truncate":
            out = bytes(good[:int(rng.integers(0, len(good)))])
        elif kind == "bitflip":
            for _ in range(int(rng.integers(1, 8))):
                i = int(rng.integers(len(good)))
                good[i] ^= 1 << int(rng.integers(8))
            out = bytes(good)
        elif kind == "crc":
            good[-1] ^= 0xFF
            out = bytes(good)
        elif kind == "length":
            good[1] = int(rng.integers(256))
            out = bytes(good)
        elif kind == "unknown_id":
            good[7:10] = int(rng.integers(60000, 1 << 24)).to_bytes(3, "little")
            out = bytes(good)
        else:  # multi
            out = bytes(good) + self.make_valid(rng, "ok") + rng.bytes(int(rng.integers(0, 20)))
        if len(self.history) < 200:
            self.history.append(out)
        return out


def _wrench_factory(codec: Codec):
    def make(rng, kind: str) -> bytes:
        tau = rng.normal(0, 50, 6)
        target = (1, 1)
        if kind == "nonfinite":
            tau[int(rng.integers(6))] = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
        elif kind == "range":
            tau[int(rng.integers(6))] = float(rng.choice([-1, 1])) * rng.uniform(2e3, 1e30)
        elif kind == "target":
            target = (int(rng.integers(2, 256)), int(rng.integers(0, 256)))
        frame = int(rng.integers(0, 4))
        return codec.pack(M.wrench(int(frame * 1e5), frame, tau, 0, *target))
    return make


def _manual_factory(codec: Codec):
    def make(rng, kind: str) -> bytes:
        axes = {a: int(v) for a, v in zip("xytsr", rng.integers(-1000, 1001, 5), strict=True)}
        axes["z"] = int(rng.integers(0, 1001))
        target = 1
        if kind == "nonfinite":     # integers: the nearest thing is the "axis invalid" marker
            axes["xyzrst"[int(rng.integers(6))]] = 32767
        elif kind == "range":
            axes["xyzrst"[int(rng.integers(6))]] = int(rng.choice([-1, 1])) * int(
                rng.integers(1001, 32767))
        elif kind == "target":
            target = int(rng.integers(2, 256))
        return codec.pack(ardusub.manual_control(target, axes))
    return make


def _random_state(rng, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A state (eta, nu) near the origin, pitch kept off +-pi/2; for ``range`` with one position
    component absurd (1e6 .. 1e30 m)."""
    eta = rng.normal(0, 0.3, 6)
    nu = rng.normal(0, 0.2, 6)
    eta[4] = float(np.clip(eta[4], -1.4, 1.4))
    if kind == "range":
        eta[int(rng.integers(3))] = float(rng.choice([-1, 1])) * rng.uniform(1e6, 1e30)
    return eta, nu


def _telemetry_factory(codec: Codec):
    """ATTITUDE + LOCAL_POSITION_NED of one sample, in one datagram."""
    t = [0]

    def make(rng, kind: str) -> bytes:
        t[0] += 100
        eta, nu = _random_state(rng, kind)
        stamp = t[0] if kind != "target" else int(rng.integers(0, 1 << 32))
        att, lpn = ardusub_state.telemetry(stamp, eta, nu)
        if kind == "nonfinite":
            bad = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
            m = (att, lpn)[int(rng.integers(2))]
            setattr(m, list(m.fieldnames)[int(rng.integers(1, len(m.fieldnames)))], bad)
        return codec.pack(att) + codec.pack(lpn)
    return make


def _state_factory(codec: Codec):
    t = [0]

    def make(rng, kind: str) -> bytes:
        t[0] += 100_000
        eta, nu = _random_state(rng, kind)
        stamp = t[0]
        if kind == "target":
            stamp = int(rng.integers(0, 1 << 40))   # time anywhere: back, forward, repeated
        m = M.odometry(stamp, eta, nu, np.full(12, 1e-4))
        if kind == "nonfinite":
            bad = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
            field = ["x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed",
                     "q"][int(rng.integers(10))]
            if field == "q":
                m.q = list(m.q)
                m.q[int(rng.integers(4))] = bad
            else:
                setattr(m, field, bad)
        return codec.pack(m)
    return make


def fuzz_plant(n: int, seed: int, workdir: Path, profile: str = "auv-hil",
               done: tqdm | None = None) -> dict:
    """Throw n cases at a running plant (lockstep; real time with the ardusub profile) as its
    controller; returns its stats. ``done``: a progress bar, advanced by the cases sent."""
    port = free_port()
    stats, rec = workdir / "plant.json", workdir / "rec.npz"
    plant = subprocess.Popen(service_cmd("plant", "--scenario", "no-current", "--listen",
                                         f"udp://127.0.0.1:{port}", "--stats-json", str(stats),
                                         "--record", str(rec), "--profile", profile),
                             env=service_env(), stderr=subprocess.DEVNULL)
    if profile == "ardusub":
        codec = Codec(255, d.MAV_COMP_ID_MISSIONPLANNER)
        mut = Mutator(seed, _manual_factory(codec))
    else:
        codec = Codec(254, d.MAV_COMP_ID_ONBOARD_COMPUTER)
        mut = Mutator(seed, _wrench_factory(codec))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.2)
    try:
        if not hello_plant(sock, codec, port):
            raise ServiceError("fuzz: the plant never answered")
        sock.setblocking(False)
        for i in range(n):
            sock.sendto(mut.case(), ("127.0.0.1", port))
            if i % 200 == 0:
                if done is not None and i:
                    done.update(200)
                time.sleep(0.002)   # let the plant drain its socket buffer
                try:
                    while sock.recv(65535):
                        pass
                except (BlockingIOError, ConnectionRefusedError):
                    pass
        time.sleep(0.5)
        alive = plant.poll() is None
    finally:
        plant.send_signal(signal.SIGTERM)
        code = plant.wait(timeout=30)
        sock.close()
    s = json.loads(stats.read_text())
    taus = np.load(rec)["tau"]
    applied = taus[~np.isnan(taus).all(axis=1)]
    return {"stats": s, "alive_during": alive, "exit_code": code, "cases": mut.counts,
            "applied_finite": bool(np.all(np.isfinite(applied))),
            "applied_max_abs": float(np.abs(applied).max()) if len(applied) else 0.0}


class _CommandWatch:
    """Reads what the bridge sends back and counts its commands, and the non-finite or (for
    MANUAL_CONTROL) out-of-range ones."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.codec = Codec(1, 1)
        self.w_max = np.array(ardusub.DEFAULT_MANUAL_MAX)
        self.wrenches = self.nonfinite = 0

    def drain(self) -> None:
        """Everything waiting on the (non-blocking) socket."""
        try:
            while True:
                for m in self.codec.parse(self.sock.recv(65535)):
                    kind = m.get_type()
                    if kind == "AUV_WRENCH":
                        self.wrenches += 1
                        self.nonfinite += not np.all(np.isfinite(M.read_wrench(m)))
                    elif kind == "MANUAL_CONTROL":
                        self.wrenches += 1
                        self.nonfinite += ardusub.manual_error(m) is not None or not np.all(
                            np.isfinite(ardusub.manual_to_wrench(m, self.w_max)))
        except BlockingIOError:
            pass


_ARMED_MANUAL = d.MAVLink_heartbeat_message(
    d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
    d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
    ardusub.ARDUSUB_MODE_MANUAL, d.MAV_STATE_ACTIVE, 3)


def _ardusub_ready(sock: socket.socket, peer, codec: Codec, watch: _CommandWatch) -> None:
    """Be an ArduSub armed in MANUAL with a position (heartbeat, valid telemetry at 20 Hz) until
    the bridge commands: it waits for all that (and for parameters it gets no answer to)."""
    end = time.monotonic() + 60
    t_ms = 0
    while watch.wrenches == 0:
        if time.monotonic() > end:
            raise ServiceError("fuzz: the ArduSub bridge never commanded")
        t_ms += 50
        sock.sendto(codec.pack(_ARMED_MANUAL), peer)
        for m in ardusub_state.telemetry(t_ms, np.zeros(6), np.zeros(6)):
            sock.sendto(codec.pack(m), peer)
        time.sleep(0.05)
        watch.drain()


def fuzz_bridge(n: int, seed: int, workdir: Path, autopilot: str = "auv-hil",
                done: tqdm | None = None) -> dict:
    """Act as the vehicle for a running bridge (lockstep; real time for an ArduSub) and throw n
    state cases at it. Every command it sends must be finite (and, for ArduSub, in range).
    ``done``: a progress bar, advanced by the cases sent."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    stats = workdir / "bridge.json"
    ctrl = "mpc1-robust" if autopilot == "ardusub" else "mpc1"
    bridge = subprocess.Popen(service_cmd("bridge", "--controller", ctrl, "--connect",
                                          f"udp://127.0.0.1:{port}", "--scenario", "no-current",
                                          "--stats-json", str(stats), "--autopilot", autopilot),
                              env=service_env(), stderr=subprocess.DEVNULL)
    codec = Codec(1, 1)
    mut = Mutator(seed, _telemetry_factory(codec) if autopilot == "ardusub"
                  else _state_factory(codec))
    watch = _CommandWatch(sock)
    sock.settimeout(60)
    try:
        try:
            _, peer = sock.recvfrom(4096)   # the bridge's first heartbeat
        except TimeoutError:
            raise ServiceError("fuzz: the bridge sent no heartbeat within 60 s") from None
        sock.setblocking(False)
        if autopilot == "ardusub":
            _ardusub_ready(sock, peer, codec, watch)
        for i in range(n):
            if autopilot == "ardusub" and i % 200 == 0:
                sock.sendto(codec.pack(_ARMED_MANUAL), peer)   # it stays armed in MANUAL
            sock.sendto(mut.case(), peer)
            if i % 20 == 0:   # paced so the bridge's socket buffer never overflows
                if done is not None and i:
                    done.update(20)
                time.sleep(0.002)
                watch.drain()
        time.sleep(1.0)
        watch.drain()
        alive = bridge.poll() is None
    finally:
        bridge.send_signal(signal.SIGTERM)
        code = bridge.wait(timeout=30)
        sock.close()
    return {"stats": json.loads(stats.read_text()), "alive_during": alive, "exit_code": code,
            "cases": mut.counts, "wrenches_seen": watch.wrenches,
            "wrenches_nonfinite": watch.nonfinite}


def run_fuzz(cases: int, seed: int, profile: str = "auv-hil", progress: bool = False) -> dict:
    """Both harnesses, ``cases`` datagrams each, in a scratch directory. ``progress``: a bar of
    the cases sent (both services) with its ETA on stderr."""
    import tempfile
    with (tempfile.TemporaryDirectory(prefix="auv-hil-fuzz-") as tmp,
          bar(2 * cases, "fuzz", "case", progress) as done):
        t0 = time.monotonic()
        done.set_postfix_str("plant")
        plant = fuzz_plant(cases, seed, Path(tmp), profile, done)
        done.update(cases - done.n)
        t1 = time.monotonic()
        done.set_postfix_str("bridge")
        bridge = fuzz_bridge(cases, seed + 1, Path(tmp), profile, done)
        t2 = time.monotonic()
    return {"cases_each": cases, "seed": seed, "profile": profile, "plant": plant,
            "bridge": bridge,
            "plant_wall_s": t1 - t0, "bridge_wall_s": t2 - t1}
