"""The ardupilot-json plant's compiled frame (plant_sim/json_frame.py) and loop
(plant_sim/json_loop.py): the same bytes as the Python protocol code, the same refusals, and
the same answers through the socket loop as through ``handle``."""

from __future__ import annotations

import socket
import subprocess
import time

import numpy as np
import pytest

from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.model.vehicle import load_vehicle
from plant_sim.json_frame import (
    KINDS,
    OK,
    PART_START,
    PART_TEXT,
    REPLY_BYTES,
    decode,
    encode,
    wrench,
)
from plant_sim.json_protocol import BadPacket, check_pwm, encode_reply, encode_servo, parse_servo


def test_the_compiled_reply_is_the_protocol_text_byte_for_byte():
    rng = np.random.default_rng(21)
    buf = np.empty(REPLY_BYTES, np.uint8)
    for i in range(20000):
        sens = rng.standard_normal(16) * 10.0 ** rng.integers(-12, 12)
        sens[i % 16] = (0.0, -0.0, 1e9, 999999999.5, 1e-5, 9.99999999e-5, 123.0)[i % 7]
        pos = rng.standard_normal(3) * 10.0 ** rng.integers(-4, 4)
        fc = int(rng.integers(0, 2 ** 32))
        n = encode(fc, 1200, sens, pos, PART_TEXT, PART_START, buf)
        assert bytes(buf[:n]) == encode_reply(fc / 1200, sens, pos), (sens, pos, fc)


@pytest.mark.parametrize("data", [
    b"\x01\x02", encode_servo(1200, 3, [1500] * 8)[:-2], encode_servo(1200, 3, [1500] * 8) + b"x",
    b"\x00\x01" + encode_servo(1200, 3, [1500] * 8)[2:], encode_servo(0, 3, [1500] * 8),
    encode_servo(1200, 3, [2000] + [1500] * 7), encode_servo(1200, 3, [1500] * 8 + [2300]),
    encode_servo(1200, 3, [0] * 8 + [1000]), encode_servo(1200, 2 ** 32 - 1, [1100] * 8),
    encode_servo(400, 9, [1500] * 32, magic=29569)])
def test_the_compiled_decode_refuses_what_the_protocol_refuses(data):
    pwm = np.zeros(8, np.int64)
    status, rate, fc = decode(data, 8, 1100.0, 1900.0, pwm)
    try:
        pkt = parse_servo(data)
        check_pwm(pkt, 8, 1100, 1900)
    except BadPacket as exc:
        assert KINDS[status] == exc.kind
        return
    assert status == OK and (rate, fc) == (pkt.frame_rate, pkt.frame_count)
    assert list(pwm) == list(pkt.pwm[:8])


def test_the_compiled_thruster_map_is_the_vehicles():
    th = load_vehicle("bluerov2-heavy").thrusters
    rng = np.random.default_rng(3)
    tau = np.empty(6)
    for _ in range(200):
        pwm = rng.integers(1100, 1901, th.n)
        pwm[rng.integers(0, th.n)] = rng.choice([0, 1490, 1510])   # no pulse, dead band
        wrench(pwm, th.A, th.pwm_neutral, th.pwm_half_range, th.deadband, th.max_thrust,
               th.curve == "quadratic", tau)
        np.testing.assert_allclose(tau, th.wrench(pwm), rtol=1e-12, atol=1e-12)


def test_the_compiled_loop_answers_as_handle_does(tmp_path):
    """A plant service (its plain frames in the compiled loop) against the same service class
    in-process (every frame through handle): the same bytes, through a re-send and a gap."""
    from plant_sim.config import PlantConfig
    from plant_sim.json_physics import JsonPhysicsService
    pwm = [1650, 1400, 1600, 1350, 1560, 1450, 1540, 1470]
    frames = [*range(0, 300), 299, *range(305, 400)]          # a re-send, then 5 missed
    port = free_port()
    proc = subprocess.Popen(service_cmd(
        "plant", "--profile", "ardupilot-json", "--scenario", "bluerov2-docking", "--listen",
        f"udp://127.0.0.1:{port}", "--release", "thrust", "--duration", "30"),
        env=service_env(), stderr=subprocess.PIPE, text=True)
    ref = JsonPhysicsService(PlantConfig(scenario="bluerov2-docking",
                                         listen=f"udp://127.0.0.1:{free_port()}",
                                         release="thrust", duration=30.0))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.5)
    try:
        first = encode_servo(1200, 0, [1500] * 8)
        deadline = time.monotonic() + 120       # a clean clone compiles the kernels first
        while True:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            sock.sendto(first, ("127.0.0.1", port))
            try:
                got = sock.recv(4096)
                break
            except TimeoutError:
                continue
        assert got == ref.handle(first)
        sock.settimeout(0.2)
        try:                                    # the answers to the first one's re-sends
            while True:
                assert sock.recv(4096) == got
        except TimeoutError:
            sock.settimeout(5.0)
        for fc in frames[1:]:
            pkt = encode_servo(1200, fc, pwm if fc > 10 else [1500] * 8)
            sock.sendto(pkt, ("127.0.0.1", port))
            assert sock.recv(4096) == ref.handle(pkt), fc
    finally:
        ref.close()
        proc.kill()
        proc.communicate()
