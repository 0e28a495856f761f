"""ArduSub's own firmware in the loop: thrusters as vehicle data, the PWM -> wrench map against
ArduSub's factor table, ArduSub's MANUAL mixer against the firmware's recorded PWM, the JSON
physics protocol against a recorded SITL exchange, malformed servo packets, the physics frame
against its numpy reference, the bridge's session with the firmware, and, where the firmware is
given (``AUV_HIL_ARDUSUB_SITL``), the whole loop: docking, and a bridge killed mid-run."""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.link.ardusub_mixer import ThrusterScale, manual_to_pwm
from auv_hil.link.wire import dialect as d
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.thrusters import factor_table, factor_wrench, thrusters_from_section
from auv_hil.model.tomlcheck import Section
from auv_hil.model.vehicle import load_vehicle
from plant_sim.json_kernel import GRAVITY, SENSORS, sensors
from plant_sim.json_protocol import (
    BadPacket,
    check_pwm,
    encode_reply,
    encode_servo,
    parse_servo,
)

FIXTURE = Path(__file__).parent / "data" / "ardusub_json_exchange.json"
FIRMWARE = os.environ.get("AUV_HIL_ARDUSUB_SITL")
needs_firmware = pytest.mark.skipif(
    not FIRMWARE or not os.access(FIRMWARE, os.X_OK),
    reason="ArduSub SITL firmware not given: set AUV_HIL_ARDUSUB_SITL to an ardusub binary "
    "(./waf configure --board sitl && ./waf sub in ArduPilot)")
AXES_STICK = {"x": 0, "y": 0, "z": 500, "r": 0, "s": 0, "t": 0}
# the firmware runs' speed-up target: the gate holds the firmware until the bridge answers each
# state, so the loop does not depend on it; the machine sets what is reached (2-3x when loaded)
FW_SPEEDUP = 10.0


def _fixture() -> list[dict]:
    return json.loads(FIXTURE.read_text())["exchanges"]


def _labelled() -> dict[str, tuple[int, ...]]:
    """Label -> the thrusters' PWM the firmware sent for that MANUAL_CONTROL (armed, settled)."""
    return {r["label"].removeprefix("moving, "): parse_servo(bytes.fromhex(r["servo"])).pwm[:8]
            for r in _fixture() if r["label"] not in ("boot", "booting", "moving")}


def _stick(label: str) -> dict[str, int]:
    axes = dict(AXES_STICK)
    if label != "neutral":
        for part in label.split(","):
            k, v = part[0], part[1:]
            axes[k] = int(v)
    return axes


# -- thrusters as data --------------------------------------------------------------------------
def _thr(**over) -> dict:
    t = {"frame": "vectored_6dof", "layout": "factors", "curve": "quadratic",
         "max_thrust": {"value": 51.48, "unit": "N", "source": "s"},
         "pwm_neutral": {"value": 1500.0, "unit": "us", "source": "s"},
         "pwm_half_range": {"value": 400.0, "unit": "us", "source": "s"},
         "deadband": {"value": 25.0, "unit": "us", "source": "s"},
         "mount_radius": {"value": 0.25, "unit": "m", "source": "s"}}
    t.update(over)
    return {k: v for k, v in t.items() if v is not None}


def _geometry(flip: int | None = None) -> dict:
    """A BlueROV2-like geometry: horizontal thrusters at 45 deg, vertical ones pushing down."""
    c = 2 ** -0.5
    motors = [((0.15, 0.1, 0), (-c, c, 0)), ((0.15, -0.1, 0), (-c, -c, 0)),
              ((-0.15, 0.1, 0), (c, c, 0)), ((-0.15, -0.1, 0), (c, -c, 0)),
              ((0.12, 0.22, 0), (0, 0, 1)), ((0.12, -0.22, 0), (0, 0, 1)),
              ((-0.12, 0.22, 0), (0, 0, 1)), ((-0.12, -0.22, 0), (0, 0, 1))]
    if flip is not None:
        p, dvec = motors[flip]
        motors[flip] = (p, tuple(-v for v in dvec))
    return _thr(layout="geometry", mount_radius=None, geometry_source="test",
                motor=[{"position": list(p), "direction": list(dv)} for p, dv in motors])


def test_thruster_tables_are_validated():
    th = thrusters_from_section(Section(_thr(), "t.toml", "thrusters"))
    assert th.n == 8 and th.frame_config == 2
    cases = [(_thr(frame="hexa"), "frame"), (_thr(deadband={"value": 400.0, "unit": "us",
                                                            "source": "s"}), "deadband"),
             (_thr(max_thrust={"value": 51.0, "unit": "kgf", "source": "s"}), "unit"),
             (_thr(max_thrust={"value": -1.0, "unit": "N", "source": "s"}), "max_thrust"),
             (_thr(curve="cubic"), "curve"), (_thr(extra=1), "unknown key"),
             (_thr(layout="geometry", mount_radius=None, geometry_source="x",
                   motor=[{"position": [0, 0, 0], "direction": [1, 0, 0]}]), "need 8"),
             (_geometry() | {"motor": [{"position": [0, 0, 0], "direction": [2, 0, 0]}] * 8},
              "unit vector"),
             (_geometry(flip=2), "thruster 3 pushes")]
    for data, msg in cases:
        with pytest.raises(ConfigError, match=msg):
            thrusters_from_section(Section(data, "t.toml", "thrusters"))
    geo = thrusters_from_section(Section(_geometry(), "t.toml", "thrusters"))
    assert geo.layout == "geometry" and geo.A.shape == (6, 8)


def test_vehicles_with_thrusters():
    blue, nami = load_vehicle("bluerov2-heavy"), load_vehicle("naminow-d")
    assert blue.thrusters.frame == nami.thrusters.frame == "vectored_6dof"
    assert blue.linear_damping["Xu"] == -13.7 and nami.linear_damping == {}
    assert all(blue.sources[k] for k in ("m", "Xudot", "Xuu", "Xu", "Iz"))
    assert blue.thrusters.sources["max_thrust"] and load_vehicle("remus100").thrusters is None
    # the Naminow-D's assumed set reaches mpc1-robust's limits at ArduSub's default gain 0.5
    full = ThrusterScale(nami.thrusters, 0.5).max_wrench
    assert np.all(full >= [800, 800, 800, 300, 300, 300])


@pytest.mark.parametrize("vehicle", ["bluerov2-heavy", "naminow-d"])
def test_pwm_to_wrench_matches_ardusub_factor_table(vehicle):
    th = load_vehicle(vehicle).thrusters
    F = factor_table("vectored_6dof")
    # each thruster pushes along ArduSub's factors: forces (forward, lateral, -throttle), moments
    # (roll, pitch, yaw) at the mount radius, sign and magnitude
    r = np.abs(th.A[3:]).max()     # the mount radius
    assert np.allclose(th.A, factor_wrench(F, r))
    # the firmware's own PWM for each single-axis stick gives that axis alone, with the sign of
    # the stick and the magnitude the factor table and the thrust curve give
    pwm = _labelled()
    for label, axis, sign in (("x+500", 0, 1), ("x-500", 0, -1), ("y+500", 1, 1),
                              ("z900", 2, -1), ("z100", 2, 1), ("t+200", 3, 1),
                              ("s+200", 4, 1), ("r+500", 5, 1)):
        tau = th.wrench(pwm[label])
        o = (np.array(pwm[label]) - 1500) / 400
        col = {0: F[:, 4], 1: F[:, 5], 2: -F[:, 3], 3: F[:, 0] * r, 4: F[:, 1] * r,
               5: F[:, 2] * r}[axis]
        expect = th.max_thrust * np.sum(np.abs(col) * o ** 2)
        assert np.sign(tau[axis]) == sign, (label, tau)
        assert tau[axis] == pytest.approx(sign * expect, rel=1e-12), label
        others = np.delete(tau, axis)
        assert np.all(np.abs(others) <= 1e-9 * abs(tau[axis])), (label, tau)
    # neutral and "no pulse" are no thrust; inside the dead band too
    assert not th.wrench([1500] * 8).any() and not th.wrench([0] * 8).any()
    assert not th.wrench([1520, 1480] * 4).any()


def test_mixer_model_matches_the_firmware():
    th = load_vehicle("bluerov2-heavy").thrusters
    for label, pwm in _labelled().items():
        assert tuple(manual_to_pwm(th, _stick(label), 0.5).astype(int)) == pwm, label


def test_thruster_scale_inverts_the_mixer():
    th = load_vehicle("bluerov2-heavy").thrusters
    sc = ThrusterScale(th, 0.5)
    assert np.allclose(sc.max_wrench, [51.48, 51.48, 51.48, 51.48, 51.48, 12.87])
    for axis in range(6):
        for frac in (0.1, 0.5, 0.9):
            tau = np.zeros(6)
            tau[axis] = frac * sc.max_wrench[axis] * (-1) ** axis
            axes, clipped = sc.to_manual(tau)
            assert not clipped.any()
            # within the PWM's 1 us step near that output (quadratic curve)
            assert np.allclose(sc.applied(axes), tau, atol=0.02 * sc.max_wrench[axis])
    axes, clipped = sc.to_manual([500.0, 0, 0, 0, 0, 0])
    assert clipped.tolist() == [True, False, False, False, False, False] and axes["x"] == 1000


# -- the JSON physics protocol ------------------------------------------------------------------
def test_json_packets_round_trip_against_a_recorded_sitl_exchange(tmp_path):
    from plant_sim.config import PlantConfig
    from plant_sim.json_physics import JsonPhysicsService
    rows = _fixture()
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


# -- the bridge's session with the firmware -----------------------------------------------------
def test_session_waits_for_the_firmware_in_order():
    from bridge.ardusub_session import ArduSubSession
    s = ArduSubSession(1, 255)
    mav = d.MAVLink(None, 1, 1)

    def feed(m) -> None:
        s.on_message(mav.parse_buffer(m.pack(mav))[0])

    assert "no heartbeat" in s.waiting_for() and s.outgoing() == []
    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81, 19, 4, 3))   # disarmed
    out = s.outgoing()
    kinds = sorted(m.get_type() for m in out)
    assert kinds == ["COMMAND_LONG"] * 3 + ["PARAM_REQUEST_READ"] * 4
    assert {m.param1 for m in out if m.get_type() == "COMMAND_LONG"} == {30, 32, 36}
    assert "no position" in s.waiting_for()
    feed(d.MAVLink_param_value_message(b"MAV_GCS_SYSID", 200, 2, 1, 0))
    assert "GCS sysid mismatch" in s.waiting_for()
    feed(d.MAVLink_param_value_message(b"MAV_GCS_SYSID", 255, 2, 1, 0))
    feed(d.MAVLink_param_value_message(b"JS_GAIN_DEFAULT", 0.5, 9, 1, 0))
    feed(d.MAVLink_local_position_ned_message(15000, 0, 0, 0, 0, 0, 0))
    assert s.waiting_for().startswith("ArduSub is disarmed: arming")
    arm = [m for m in s.outgoing() if m.get_type() == "COMMAND_LONG"
           and m.command == d.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm and arm[0].param1 == 1 and s.js_gain == 0.5 and s.firmware
    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81 | 128, 2, 4, 3))   # STABILIZE
    assert "not MANUAL" in s.waiting_for()
    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81 | 128, 19, 4, 3))
    assert s.waiting_for() is None
    assert [m.param1 for m in s.closing()] == [0, 0, 0]      # it disarms what it armed


def test_the_heartbeat_timeout_stretches_with_a_slow_vehicle_clock(monkeypatch):
    from bridge import ardusub_session
    from bridge.ardusub_session import HEARTBEAT_LOST_MAX_S, HEARTBEAT_LOST_S, ArduSubSession
    now = [50.0]
    monkeypatch.setattr(ardusub_session.time, "monotonic", lambda: now[0])
    s = ArduSubSession(1, 255)
    mav = d.MAVLink(None, 1, 1)
    s.on_message(mav.parse_buffer(d.MAVLink_heartbeat_message(
        d.MAV_TYPE_SUBMARINE, 3, 81, 19, 4, 3).pack(mav))[0])
    now[0] += HEARTBEAT_LOST_S + 0.1
    assert not s.heartbeat_alive()             # no clock known: wall time
    for i in range(40):                        # a vehicle clock at 0.25x
        s._clock.append((now[0] + i * 0.1, i * 0.025))
    assert s.vehicle_rate() == pytest.approx(0.25)
    assert s.heartbeat_alive()                 # 3 s of wall is 0.75 s of its time: not lost
    now[0] += 4 * HEARTBEAT_LOST_S
    assert not s.heartbeat_alive()
    s._clock.clear()
    for i in range(40):                        # at 0.001x: capped
        s._clock.append((now[0] + i * 0.1, i * 1e-4))
    now[0] = s.hb_wall + HEARTBEAT_LOST_MAX_S + 0.1
    assert not s.heartbeat_alive()


# -- the firmware in the loop: the report's rules, and the gate ----------------------------------
def test_a_missing_estimate_is_a_stated_reason():
    from auv_hil.harness.ardusub_sitl import estimator_error
    t = np.arange(0.0, 20.0, 0.02)
    x = np.zeros((len(t), 12))
    x[:, 2] = 1.0
    eta = np.zeros((len(t), 6))
    eta[:, 2] = 1.01                       # 10 mm deep of the truth
    err, why = estimator_error(t, x, t, eta, 20.0)
    assert why is None and err["z_mm"] == pytest.approx(10.0) and err["x_mm"] == 0.0
    # the bridge's estimates end 8 s before the plant's truth does: no error, and why
    err, why = estimator_error(t, x, t[:600], eta[:600], 20.0)
    assert set(err.values()) == {None} and "no estimate in the last 5 s" in why
    assert "11.98 s" in why or "0.0-12.0 s" in why
    err, why = estimator_error(t, x, np.zeros(0), np.zeros((0, 6)), 20.0)
    assert set(err.values()) == {None} and "never commanded" in why


def test_a_broach_is_the_hull_coming_up_through_the_surface_to_a_deep_target():
    """The report's broach is the metrics' (``broached_at``): the BlueROV2's 254 mm hull breaks
    the surface when its CB is shallower than 0.127 m."""
    from auv_hil.offline.metrics import broached_at

    def rows(z):
        x = np.zeros((len(z), 12))
        x[:, 2] = z
        return x

    ref = np.zeros((5, 6))
    ref[:, 2] = 1.3
    top = 0.127
    assert broached_at(rows([1.6, 1.4, 1.3, 1.3, 1.3]), ref, top) is None
    assert broached_at(rows([1.6, 0.8, 0.1, -12.9, np.nan]), ref, top) == 2   # issue 19's flight
    assert broached_at(rows([0.5, 0.2, 0.0, 0.0, 0.0]), np.zeros((5, 6)), top) is None  # asked


def test_the_gate_holds_the_firmware_while_the_bridge_lags(monkeypatch):
    import signal

    from auv_hil.harness import ardusub_relay
    from auv_hil.harness.ardusub_relay import Gate
    sent: list[int] = []
    now = [100.0]
    monkeypatch.setattr(ardusub_relay.time, "monotonic", lambda: now[0])
    g = Gate(states=1)
    g.bridge_pid = os.getpid()                 # a bridge that runs (this test): never asleep
    monkeypatch.setattr(g, "_signal", sent.append)
    for _ in range(5):
        g.on_state()
    assert sent == []                          # no firmware yet, no command yet: never holds
    g.pid = 12345
    g.on_command()                             # the bridge commands: the count starts
    g.on_state()
    g.on_command()                             # answered: no lag
    g.on_state()
    assert sent == [] and g.lag() == 1
    g.on_state()                               # two unanswered: held
    assert sent == [signal.SIGSTOP] and g.held_at == 100.0
    g.on_command()
    assert g.poll() is None and sent == [signal.SIGSTOP, signal.SIGCONT]   # caught up
    g.on_state()
    g.on_state()
    assert sent[-1] == signal.SIGSTOP
    now[0] += ardusub_relay.GATE_QUIET_S / 2
    g.poll()
    assert sent[-1] == signal.SIGSTOP          # no answer yet: still held
    now[0] += ardusub_relay.GATE_MAX_HOLD_S
    assert "let go" in g.poll() and sent[-1] == signal.SIGCONT and not g.armed
    for _ in range(5):
        g.on_state()
    assert sent[-1] == signal.SIGCONT          # open until the next command
    assert g.counts["gate_holds"] == 2 and g.counts["gate_timeouts"] == 1
    g.hold()                                   # the session's hold (a new bridge loading)
    now[0] += 10 * ardusub_relay.GATE_MAX_HOLD_S
    assert g.poll() is None and sent[-1] == signal.SIGSTOP      # kept until opened
    g.open()
    assert sent[-1] == signal.SIGCONT and g.held_at is None
    # the default: every state waits for its answer (a lockstep through the relay); a state
    # the bridge skips costs one quiet period, then the count starts again (no pid: by its
    # silence)
    g, sent[:] = Gate(), []
    monkeypatch.setattr(g, "_signal", sent.append)
    g.pid = 1
    g.on_command()
    g.on_state()
    assert sent == [signal.SIGSTOP]
    g.on_command()
    g.poll()
    assert sent == [signal.SIGSTOP, signal.SIGCONT]
    g.on_state()
    now[0] += 2 * ardusub_relay.GATE_QUIET_NO_PID_S   # skipped: quiet since its last command
    g.poll()
    assert sent[-1] == signal.SIGCONT and g.lag() == 0
    # with the bridge's pid: held while it runs (starved or computing), let go once it sleeps
    sleeper = subprocess.Popen(["sleep", "30"])
    try:
        g.bridge_pid = os.getpid()             # this test, running
        g.on_state()
        now[0] += 10 * ardusub_relay.GATE_QUIET_S
        g.poll()
        assert sent[-1] == signal.SIGSTOP
        g.bridge_pid = sleeper.pid
        time.sleep(0.05)
        g.poll()
        assert sent[-1] == signal.SIGCONT and g.lag() == 0
    finally:
        sleeper.kill()
        sleeper.wait()
    with pytest.raises(ValueError, match="states"):
        Gate(states=-1)


def _ok(res: dict) -> None:
    """Docked onto ArduSub's own estimate: the truth's final position error within 20 mm of
    the estimator's (and its depth error within 20 mm of the estimator's depth error), no
    divergence, no broach, and an estimate at the end (or the report's reason why not)."""
    fe, ee = res["final_error"], res["estimator_error"]
    assert res["estimator_missing"] is None, res["estimator_missing"]
    assert not res["broached"], res["min_depth_m"]
    assert not res["diverged"]
    pos = max(fe["x_mm"], fe["y_mm"], fe["z_mm"])
    est = max(ee["x_mm"], ee["y_mm"], ee["z_mm"])
    assert abs(pos - est) < 20.0, (fe, ee)
    assert abs(fe["z_mm"] - ee["z_mm"]) < 20.0, (fe, ee)


def _tlog_manual_sysids(path: str) -> dict[int, int]:
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(path, dialect="common")
    seen: dict[int, int] = {}
    while (m := log.recv_match(type="MANUAL_CONTROL")) is not None:
        seen[m.get_srcSystem()] = seen.get(m.get_srcSystem(), 0) + 1
    return seen


@needs_firmware
def test_firmware_docks_the_bluerov2(tmp_path):
    """bluerov2-docking: a descent of 0.5 m with 1 m x, 1 m y and 0.5 rad of yaw, under a
    0.11 m/s current."""
    from auv_hil.harness.ardusub_sitl import ArduSubSitlOptions, run_ardusub_sitl
    tlog = str(tmp_path / "fw.tlog")
    res = run_ardusub_sitl(ArduSubSitlOptions(FIRMWARE, "mpc1-robust", "bluerov2-docking",
                                              speedup=FW_SPEEDUP, tlog=tlog))
    _ok(res)
    ps, bs = res["services"]["plant"], res["services"]["bridge"]
    assert ps["refused"] == 0 and ps["restarts"] == 0 and ps["frames_recorded"] == 2000
    assert bs["manual_scale"] == "thrusters" and bs["js_gain"] == 0.5
    assert bs["gcs_sysid"] == 255 and bs["interval_acks"] >= 2 and bs["arm_requests"] >= 1
    # (no claim on deadline misses: at a 5x speed-up a 20 ms control period is 4 ms of wall
    # time, and a scheduling hiccup on a shared machine is one; timing is the bench's to measure)
    assert bs["states_received"] > 1900
    assert _tlog_manual_sysids(tlog) == {255: res["manual_control_sysids"]["255"]}
    assert any(e == "ARMED" for _, e in res["firmware_events"])


def _variant(directory: Path, name: str, eta0: list[float], ref: list[float],
             current: list[float], duration_s: float) -> Path:
    """bluerov2-docking with another start, target, current (m/s, body) and duration (s)."""
    from auv_hil.model.tomlcheck import data_file
    text = data_file("scenarios", "bluerov2-docking").read_text()
    for key, old, new in (("name", '"bluerov2-docking"', f'"{name}"'),
                          ("duration_s", "40.0", f"{duration_s!r}"),
                          ("eta", "[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]", str(eta0)),
                          ("eta", "[1.0, 1.0, 1.5, 0.0, 0.0, 0.5]", str(ref)),
                          ("velocity", "[0.1, 0.05, 0.0]", str(current))):
        assert f"{key} = {old}" in text, key
        text = text.replace(f"{key} = {old}", f"{key} = {new}", 1)
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


# issue 19: any target shallower than the start flew the vehicle out of the water (ArduSub
# re-zeroed a depth sensor calibrated at the start depth); each under a 0.2 m/s current
VERTICAL = {
    "rise-0.3m": ([0.0, 0.0, 1.6, 0, 0, 0], [0.0, 0.0, 1.3, 0, 0, 0], 15.0),
    "rise-1m": ([0.0, 0.0, 2.0, 0, 0, 0], [0.0, 0.0, 1.0, 0, 0, 0], 20.0),
    "combined-from-2.2m": ([0.0, 0.0, 2.2, 0, 0, 0], [-1.0, 0.6, 1.6, 0, 0, 0.8], 25.0),
}


@needs_firmware
@pytest.mark.parametrize("case", VERTICAL)
def test_firmware_reaches_depths_above_and_below_its_start(tmp_path, case):
    from auv_hil.harness.ardusub_sitl import ArduSubSitlOptions, run_ardusub_sitl
    eta0, ref, duration = VERTICAL[case]
    sc = _variant(tmp_path, case, eta0, ref, [0.16, 0.12, 0.0], duration)
    res = run_ardusub_sitl(ArduSubSitlOptions(FIRMWARE, "mpc1-robust", str(sc),
                                              speedup=FW_SPEEDUP))
    _ok(res)
    assert res["min_depth_m"] > min(eta0[2], ref[2]) - 0.3      # never near the surface
    # the depth sensor reads from the surface: no re-zeroing, so the estimate follows the rise
    assert res["firmware_params"]["BARO1_GND_PRESS"] == 101325.0


@needs_firmware
def test_a_killed_bridge_leaves_ardusub_in_its_failsafe_and_a_new_one_docks():
    from auv_hil.harness.ardusub_sitl import ArduSubSitlOptions, run_ardusub_sitl
    # (the firmware is held while the new bridge loads: it docks from about 20 s on)
    res = run_ardusub_sitl(ArduSubSitlOptions(FIRMWARE, "mpc1-robust", "bluerov2-docking",
                                              speedup=FW_SPEEDUP, duration=55.0,
                                              kill_bridge_at=10.0, restart_bridge_after=2.0))
    fs = res["failsafe"]
    # the firmware's own failsafe disarmed it 5 s (FS_GCS_TIMEOUT) after the last command
    assert 3.0 <= fs["disarmed_at_vehicle_s"] - fs["killed_at_vehicle_s"] <= 8.0, fs
    texts = [e for _, e in fs["events"]]
    assert "DISARMED" in texts and any("failsafe" in t.lower() or "lost" in t.lower()
                                       for t in texts), texts
    assert texts.index("ARMED") > texts.index("DISARMED")          # the new bridge re-armed
    # the vehicle's clock stood still while the new bridge loaded
    assert fs["bridge_ready_at_vehicle_s"] - fs["restarted_at_vehicle_s"] < 1.0, fs
    ps, bs = res["services"]["plant"], res["services"]["bridge"]
    assert ps["refused"] == 0 and ps["restarts"] == 0            # no crash on our side
    assert bs["arm_requests"] >= 1 and bs["cmds_sent"] > 1000
    _ok(res)
