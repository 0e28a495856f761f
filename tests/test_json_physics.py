"""ArduPilot's JSON physics interface: packets against a recorded SITL exchange (the plant must
answer the firmware's frames as it did, moored and moving), servo packet checks, malformed
packets refused and counted while the plant serves on, and the sensors of a step of the one
RK4."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import time

import numpy as np
import pytest
from ardusub_exchange import exchange

from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.vehicle import load_vehicle
from plant_sim.json_kernel import GRAVITY, SENSORS, sensors
from plant_sim.json_protocol import (
    BadPacket,
    check_pwm,
    encode_reply,
    encode_servo,
    parse_servo,
)


# -- the JSON physics protocol ------------------------------------------------------------------
def test_json_packets_round_trip_against_a_recorded_sitl_exchange(tmp_path):
    from plant_sim.config import PlantConfig
    from plant_sim.json_physics import JsonPhysicsService
    rows = exchange()
    pkts = [parse_servo(bytes.fromhex(r["servo"])) for r in rows]
    assert all(p.frame_rate == 1200 for p in pkts)
    assert [p.frame_count for p in pkts] == sorted(p.frame_count for p in pkts)
    for r, p in zip(rows, pkts, strict=True):
        assert encode_servo(p.frame_rate, p.frame_count, p.pwm) == bytes.fromhex(r["servo"])
        rep = json.loads(r["reply"])
        assert r["reply"].endswith("\n") and ": " not in r["reply"] and ", " not in r["reply"]
        assert rep["timestamp"] == pytest.approx(p.frame_count / p.frame_rate, abs=1e-6)
        sens = [*rep["imu"]["gyro"], *rep["imu"]["accel_body"], *rep["velocity"],
                *rep["quaternion"]]
        assert encode_reply(rep["timestamp"], sens, rep["position"]).decode() == r["reply"]
    # the plant, given the firmware's packets again, answers what it answered then: moored
    # while the firmware boots, then moving under its thrust, every frame of it
    svc = JsonPhysicsService(PlantConfig(scenario="bluerov2-docking",
                                         listen=f"udp://127.0.0.1:{free_port()}",
                                         release="thrust"))
    replayed = [r for r in rows if r["label"] in ("boot", "booting")
                or r["label"].startswith("moving")]      # the other step picks come after a gap
    try:
        for r in replayed:
            assert svc.handle(bytes.fromhex(r["servo"])).decode() == r["reply"], r["label"]
    finally:
        svc.close()
    still = json.loads(rows[0]["reply"])
    assert still["imu"]["accel_body"] == pytest.approx([0, 0, -GRAVITY])
    assert still["position"] == pytest.approx([0, 0, 1.0])
    moving = [json.loads(r["reply"]) for r in rows if r["label"].startswith("moving")]
    assert len(moving) >= 400
    speeds = [np.linalg.norm(m["velocity"]) for m in moving]
    assert speeds[0] == 0.0 and max(speeds) > 1e-3        # released, then it moves


def test_servo_packet_checks():
    good = encode_servo(1200, 7, [1500] * 8)
    assert parse_servo(good).frame_count == 7 and len(good) == 40
    assert len(encode_servo(1200, 7, [1500] * 8, magic=29569)) == 72
    for data, kind in ((good[:20], "short"), (b"\x00\x00" + good[2:], "magic"),
                       (good + b"\x00", "length"), (encode_servo(0, 7, [1500] * 8), "rate")):
        with pytest.raises(BadPacket) as exc:
            parse_servo(data)
        assert exc.value.kind == kind
    for pwm in ([2500] + [1500] * 7, [1500] * 7 + [900], [1500] * 8 + [2300]):
        with pytest.raises(BadPacket, match="outside"):
            check_pwm(parse_servo(encode_servo(1200, 7, pwm)), 8, 1100, 1900)
    check_pwm(parse_servo(encode_servo(1200, 7, [0] * 8 + [1000])), 8, 1100, 1900)


def test_malformed_servo_packets_are_refused_counted_and_the_plant_serves_on(tmp_path):
    port = free_port()
    stats = tmp_path / "plant.json"
    proc = subprocess.Popen(service_cmd(
        "plant", "--profile", "ardupilot-json", "--scenario", "bluerov2-docking", "--listen",
        f"udp://127.0.0.1:{port}", "--release", "start", "--duration", "0.5", "--stats-json",
        str(stats)), env=service_env(), stderr=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.05)
    bad = [b"\x01\x02\x03", struct.pack("<HHI", 1234, 1200, 5) + b"\x00" * 32,
           encode_servo(1200, 5, [2500] + [1500] * 7), encode_servo(1200, 5, [900] * 8),
           encode_servo(0, 5, [1500] * 8), encode_servo(1200, 5, [1500] * 8)[:-2]]

    def drain() -> None:
        try:
            while True:
                sock.recv(65535)
        except TimeoutError:
            pass

    def ask(data: bytes) -> bytes | None:
        for _ in range(3):
            sock.sendto(data, ("127.0.0.1", port))
            try:
                return sock.recv(65535)
            except TimeoutError:
                continue
        return None

    try:
        deadline = time.monotonic() + 120      # a clean clone compiles the kernel first
        while ask(encode_servo(1200, 0, [1500] * 8)) is None:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
        fc = 1
        for b in bad:
            drain()
            sock.sendto(b, ("127.0.0.1", port))
            with pytest.raises(TimeoutError):   # refused: no answer ...
                sock.recv(65535)
            reply = ask(encode_servo(1200, fc, [1600] * 4 + [1500] * 4))   # ... but served on
            assert reply is not None and json.loads(reply)["timestamp"] == pytest.approx(
                fc / 1200, abs=1e-6)
            fc += 1
        drain()
        again = ask(encode_servo(1200, fc - 1, [1600] * 4 + [1500] * 4))   # a re-send
        assert again == reply
        while fc <= 700 and proc.poll() is None:   # 0.5 s of frames: the scenario ends
            sock.sendto(encode_servo(1200, fc, [1500] * 8), ("127.0.0.1", port))
            try:
                sock.recv(65535)
                fc += 1
            except TimeoutError:
                pass
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate()
    assert proc.returncode == 0, err
    s = json.loads(stats.read_text())
    assert s["refused"] == 6 and s["refused_by_kind"] == {"short": 2, "magic": 1,
                                                           "pwm_range": 2, "rate": 1}
    assert s["resends"] >= 1 and s["restarts"] == 0 and s["frames_recorded"] == 25


def test_json_sensors_of_a_step_of_the_one_rk4():
    """The ardupilot-json frame is a step of the plant's RK4 (``QuatRK4``) and its sensors: at
    rest, level and trimmed (thrust up = W - B), the specific force is -g on z whatever the
    vehicle's own g; the NED velocity is R(q) v; the quaternion is the plant's, w >= 0; and the
    linear damping slows a surge as (Xu u + Xuu u^2) / (m - Xudot) at first (to the CG's
    offset, which couples surge with pitch in M)."""
    from auv_hil.model.kinematics import Rquat, euler2q
    from auv_hil.sim.integrator import QuatRK4

    veh = load_vehicle("bluerov2-heavy")
    rk4 = QuatRK4(Model.from_vehicle(veh), Current())
    trim = np.array([0, 0, veh.B - veh.W, 0, 0, 0.0])
    sens = np.empty(SENSORS)
    s0 = np.concatenate(([0, 0, 1.0], euler2q(0, 0, 0), np.zeros(6)))
    s1, done = rk4.steps(s0, trim, 0.0, 1 / 1200, 1)
    sensors(s0, s1, 1 / 1200, sens)
    assert done == 1 and np.allclose(sens[:6], [0, 0, 0, 0, 0, -GRAVITY], atol=1e-9)
    s0[7] = 0.1
    s1, _ = rk4.steps(s0, trim, 0.0, 1 / 1200, 1)
    sensors(s0, s1, 1 / 1200, sens)
    decel = (-13.7 * 0.1 - 141.0 * 0.01) / (13.5 + 6.36)
    assert sens[3] == pytest.approx(decel, rel=5e-3)
    # a turned, moving hull: NED velocity R(q) v, the plant's own quaternion (sign w >= 0)
    q = -euler2q(0.2, -0.3, 2.9)
    s0 = np.concatenate(([1.0, -2.0, 3.0], q, [0.3, -0.1, 0.05, 0.02, -0.01, 0.03]))
    s1, _ = rk4.steps(s0, np.array([5.0, -3, 2, 0.1, 0.2, -0.1]), 0.0, 1 / 1200, 1)
    sensors(s0, s1, 1 / 1200, sens)
    assert np.allclose(sens[6:9], Rquat(s1[3:7]) @ s1[7:10], atol=1e-12)
    assert np.allclose(sens[9:13], -s1[3:7], atol=1e-15) and sens[9] > 0
    assert np.allclose(sens[0:3], s1[10:13], atol=0)


