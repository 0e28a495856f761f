"""Flood harness: a real-time plant and bridge docking while garbage pours into both.

The bridge connects to a relay instead of the plant; the relay forwards every datagram both ways
(the plant sees it as its controller, the bridge as its vehicle) and, at ``rate`` datagrams per
second towards each service, adds hostile ones: random bytes behind a MAVLink 2 magic byte, and
well-formed frames with a wrong target (an AUV_WRENCH for system 42 to the plant; an ODOMETRY from
system 42 to the bridge). The plant's garbage comes from a third address, as an attacker on the
network would send it; the bridge's from the relay's own address, which its connected socket
cannot tell from the vehicle's. Everything is seeded.

``python -m auv_hil.harness.flood`` runs the relay (used by :func:`run_flood`).
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.link.transport.udp import set_rcvbuf
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec

BURST_PERIOD_S = 0.001     # the relay's loop period (s)
MAX_BURST = 100            # hostile datagrams per service per loop at most
WRONG_TARGET_SHARE = 0.25   # of the hostile datagrams, well-formed frames for another system


class Garbage:
    """Seeded hostile datagrams for one service, drawn from a pool made once (so that the
    relay's own cost per datagram is a send, not a random draw)."""

    POOL = 4096

    def __init__(self, seed: int, to_plant: bool) -> None:
        rng = np.random.default_rng(seed)
        codec = Codec(42, 1)
        wrong = (codec.pack(M.wrench(0, 0, np.zeros(6), 0, 42, 1)) if to_plant
                 else codec.pack(M.odometry(0, np.zeros(6), np.zeros(6), np.zeros(12))))
        self.pool = [wrong if rng.random() < WRONG_TARGET_SHARE
                     else b"\xfd" + rng.bytes(int(rng.integers(8, 280)))
                     for _ in range(self.POOL)]
        self.i = 0

    def next(self) -> bytes:
        self.i = (self.i + 1) % self.POOL
        return self.pool[self.i]


def _send(sock: socket.socket, data: bytes, addr=None) -> bool:
    """Send, dropping the datagram when the far side is not there (yet) or the buffer is full."""
    try:
        if addr is None:
            sock.send(data)
        else:
            sock.sendto(data, addr)
        return True
    except OSError:
        return False


def relay(listen_port: int, plant_port: int, rate: float, seed: int, duration: float,
          stats_path: str | None) -> dict:
    """Forward bridge <-> plant for ``duration`` s (from the first datagram), flooding both at
    ``rate`` datagrams/s each; returns (and writes) what it sent."""
    to_bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    to_bridge.bind(("127.0.0.1", listen_port))
    to_plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    to_plant.bind(("127.0.0.1", 0))
    to_plant.connect(("127.0.0.1", plant_port))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    for s in (to_bridge, to_plant):
        set_rcvbuf(s, 4 << 20)
        s.setblocking(False)
    g_plant, g_bridge = Garbage(seed, True), Garbage(seed + 1, False)
    bridge_addr = None
    sent = {"forwarded_to_plant": 0, "forwarded_to_bridge": 0, "flood_to_plant": 0,
            "flood_to_bridge": 0}
    t_start = None
    while t_start is None or time.monotonic() - t_start < duration:
        ready, _, _ = select.select([to_bridge, to_plant], [], [],
                                    BURST_PERIOD_S if t_start is not None else 0.5)
        for s in ready:
            while True:
                try:
                    data, addr = s.recvfrom(65535)
                except BlockingIOError:
                    break
                except ConnectionRefusedError:   # ICMP for an earlier send: the plant is not up
                    continue
                if s is to_bridge:
                    bridge_addr = addr
                    t_start = t_start or time.monotonic()
                    sent["forwarded_to_plant"] += _send(to_plant, data)
                elif bridge_addr is not None:
                    sent["forwarded_to_bridge"] += _send(to_bridge, data, bridge_addr)
        if t_start is None:
            continue
        # keep the average rate: send what is owed since the start, at most a burst at a time
        owed = int(rate * (time.monotonic() - t_start))
        for _ in range(min(MAX_BURST, owed - sent["flood_to_plant"])):
            sent["flood_to_plant"] += _send(stranger, g_plant.next(), ("127.0.0.1", plant_port))
        for _ in range(min(MAX_BURST, owed - sent["flood_to_bridge"])):
            sent["flood_to_bridge"] += _send(to_bridge, g_bridge.next(), bridge_addr)
    elapsed = time.monotonic() - (t_start or time.monotonic())
    sent["seconds"] = elapsed
    sent["flood_rate_each"] = sent["flood_to_plant"] / elapsed if elapsed > 0 else 0.0
    if stats_path:
        Path(stats_path).write_text(json.dumps(sent, indent=2) + "\n")
    return sent


@dataclass
class FloodOptions:
    rate: float = 20000.0
    controller: str = "mpc1-robust"
    scenario: str = "max-current"
    seed: int = 0
    signing_key: str | None = None
    extra_args: list[str] = field(default_factory=list)   # for both services


def run_flood(opt: FloodOptions) -> dict:
    """A real-time docking run of ``opt.scenario`` with both services flooded for its whole
    length; the plant's and bridge's stats, the relay's counts and the docking metrics."""
    from auv_hil.model.scenario import load_scenario
    from auv_hil.offline.closed_loop import RunLog, metrics
    sc = load_scenario(opt.scenario)
    plant_port, relay_port = free_port(), free_port()
    key = ["--signing-key", opt.signing_key] if opt.signing_key else []
    with tempfile.TemporaryDirectory(prefix="auv-hil-flood-") as tmp:
        d_ = Path(tmp)
        env = service_env()
        procs = [
            subprocess.Popen(service_cmd(
                "plant", "--scenario", opt.scenario, "--clock", "realtime", "--listen",
                f"udp://127.0.0.1:{plant_port}", "--stats-json", str(d_ / "plant.json"),
                "--record", str(d_ / "rec.npz"), *key, *opt.extra_args),
                env=env, stderr=subprocess.PIPE, text=True),
            subprocess.Popen([sys.executable, "-m", "auv_hil.harness.flood", str(relay_port),
                              str(plant_port), str(opt.rate), str(opt.seed),
                              str(sc.duration_s + 2.0), str(d_ / "relay.json")], env=env,
                             stderr=subprocess.PIPE, text=True)]
        time.sleep(0.2)   # the relay binds its port before the bridge sends to it
        procs.append(subprocess.Popen(service_cmd(
            "bridge", "--controller", opt.controller, "--connect",
            f"udp://127.0.0.1:{relay_port}", "--scenario", opt.scenario, "--clock", "realtime",
            "--stats-json", str(d_ / "bridge.json"), *key, *opt.extra_args),
            env=env, stderr=subprocess.PIPE, text=True))
        plant, relay_p, bridge = procs
        try:
            # the plant writes its stats as its run ends: stop the bridge then, before it can
            # count the plant's silence on the way out as a state timeout
            deadline = time.monotonic() + sc.duration_s + 120
            while plant.poll() is None and not (d_ / "plant.json").exists():
                if time.monotonic() > deadline:
                    raise subprocess.TimeoutExpired(plant.args, sc.duration_s + 120)
                time.sleep(0.02)
            bridge.terminate()
            plant.wait(timeout=60)
            relay_p.wait(timeout=30)   # it floods 2 s past the plant's run, then reports
        except subprocess.TimeoutExpired:
            raise ServiceError("flood: the plant or the relay did not finish") from None
        finally:
            for p in (bridge, relay_p, plant):
                if p.poll() is None:
                    p.terminate()
            errs = [p.communicate(timeout=30)[1] for p in (plant, relay_p, bridge)]
        for name, f in (("plant", "plant.json"), ("bridge", "bridge.json"),
                        ("relay", "relay.json")):
            if not (d_ / f).exists():
                raise ServiceError(f"flood: the {name} wrote no stats: "
                                   f"{errs[('plant', 'relay', 'bridge').index(name)].strip()}")
        ps = json.loads((d_ / "plant.json").read_text())
        bs = json.loads((d_ / "bridge.json").read_text())
        rs = json.loads((d_ / "relay.json").read_text())
        rec = np.load(d_ / "rec.npz")
        log = RunLog(rec["t"], rec["x"], rec["ref"], rec["tau"], np.zeros(0))
    return {"rate": opt.rate, "controller": opt.controller, "scenario": sc.name,
            "signed": bool(opt.signing_key), **metrics(log),
            "real_time_factor": ps["real_time_factor"], "failsafe_events": ps["failsafe_events"],
            "state_timeouts": bs["state_timeouts"], "relay": rs,
            "services": {"plant": ps, "bridge": bs}}


def _main() -> None:
    p = argparse.ArgumentParser(prog="python -m auv_hil.harness.flood",
                                description="the flood relay of run_flood")
    p.add_argument("listen_port", type=int)
    p.add_argument("plant_port", type=int)
    p.add_argument("rate", type=float)
    p.add_argument("seed", type=int)
    p.add_argument("duration", type=float)
    p.add_argument("stats")
    a = p.parse_args()
    relay(a.listen_port, a.plant_port, a.rate, a.seed, a.duration, a.stats)


if __name__ == "__main__":
    _main()
