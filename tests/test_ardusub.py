"""The ArduSub drop-in: wrench <-> MANUAL_CONTROL mapping, a fake ArduSub built with pymavlink's
own common dialect talking to ``auv-hil bridge --autopilot ardusub``, and the closed loop
``auv-hil sitl --autopilot ardusub`` docking under max-current."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavcommon

from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.harness.sitl import SitlOptions, run_sitl
from auv_hil.link import ardusub as ardusub_state
from auv_hil.link.wire import ardusub
from auv_hil.model.kinematics import Rzyx
from auv_hil.model.scenario import load_scenario

W_MAX = np.array([800.0, 800.0, 800.0, 300.0, 300.0, 300.0])
STEP = W_MAX / np.array([1000, 1000, 500, 1000, 1000, 1000])   # one count per axis


def _through_pymavlink(m):
    """Pack with our dialect, decode with pymavlink's stock common dialect."""
    ours = ardusub.d.MAVLink(None, srcSystem=255, srcComponent=190)
    theirs = mavcommon.MAVLink(None)
    return theirs.parse_buffer(m.pack(ours))[0]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_round_trip_within_quantisation(u):
    tau = np.array(u) * W_MAX
    axes, clipped = ardusub.wrench_to_manual(tau, W_MAX)
    assert not clipped.any()
    m = _through_pymavlink(ardusub.manual_control(1, axes))
    assert m.get_type() == "MANUAL_CONTROL" and m.target == 1
    assert m.enabled_extensions == 0b11
    assert ardusub.manual_error(m) is None
    back = ardusub.manual_to_wrench(m, W_MAX)
    assert np.all(np.abs(back - tau) <= STEP / 2 + 1e-9)


def test_axis_conventions_and_saturation():
    axes, clipped = ardusub.wrench_to_manual([0, 0, 0, 0, 0, 0], W_MAX)
    assert axes == {"x": 0, "y": 0, "z": 500, "t": 0, "s": 0, "r": 0} and not clipped.any()
    # +Z is down (FRD): ArduSub's throttle below neutral
    axes, _ = ardusub.wrench_to_manual([0, 0, 400, 0, 0, 0], W_MAX)
    assert axes["z"] == 250
    axes, clipped = ardusub.wrench_to_manual([1600, -50, -2000, 0, 450, -30], W_MAX)
    assert clipped.tolist() == [True, False, True, False, True, False]
    assert (axes["x"], axes["z"], axes["s"], axes["r"]) == (1000, 1000, 1000, -100)
    m = _through_pymavlink(ardusub.manual_control(1, axes))
    back = ardusub.manual_to_wrench(m, W_MAX)
    assert np.all(np.abs(back - [800, -50, -800, 0, 300, -30]) <= STEP / 2)


def test_out_of_range_and_disabled_axes():
    m = mavcommon.MAVLink_manual_control_message(1, 1200, 0, 500, 0, 0)
    assert "x = 1200" in ardusub.manual_error(m)
    m = mavcommon.MAVLink_manual_control_message(1, 0, 0, -3, 0, 0)
    assert "z = -3" in ardusub.manual_error(m)
    # no extensions enabled: pitch and roll are zero whatever s and t say; INT16_MAX = invalid
    m = mavcommon.MAVLink_manual_control_message(1, 32767, 500, 500, 0, 0, 0, 0, 900, 900)
    assert ardusub.manual_error(m) is None
    assert np.allclose(ardusub.manual_to_wrench(m, W_MAX), [0, 400, 0, 0, 0, 0])


def test_state_from_attitude_and_local_position():
    eta = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 2.5])
    nu = np.array([0.3, -0.1, 0.05, 0.01, 0.02, -0.03])
    asm = ardusub_state.StateAssembler()
    att, lpn = (_through_pymavlink(m) for m in ardusub_state.telemetry(1234, eta, nu))
    assert asm.add(att) is None
    s = asm.add(lpn)
    assert s.t_usec == 1_234_000
    assert np.allclose(s.eta, eta, atol=1e-6) and np.allclose(s.nu, nu, atol=1e-6)
    # halves with different stamps: the older is carried forward to the newer one's time
    asm.add(mavcommon.MAVLink_attitude_message(2000, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5))
    s = asm.add(mavcommon.MAVLink_local_position_ned_message(2020, 0, 0, 0, 1.0, 0, 0))
    assert s.t_usec == 2_020_000 and s.eta[5] == pytest.approx(1.0 + 0.5 * 0.02)
    asm.add(mavcommon.MAVLink_attitude_message(2060, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    s = asm.add(mavcommon.MAVLink_local_position_ned_message(2040, 5.0, 0, 0, 1.0, 0, 0))
    assert s.t_usec == 2_060_000 and s.eta[0] == pytest.approx(5.0 + 1.0 * 0.02)
    assert asm.skewed == 2
    # a position with no attitude close enough in time gives no state
    far = mavcommon.MAVLink_local_position_ned_message(5000, 0, 0, 0, 0, 0, 0)
    assert asm.add(far) is None and asm.unpaired == 1
    with pytest.raises(ValueError, match="non-finite"):
        asm.add(mavcommon.MAVLink_attitude_message(1, float("nan"), 0, 0, 0, 0, 0))


class FakeArduSub:
    """ArduSub seen from the link: sysid 1, stock pymavlink dialect, armed in MANUAL, streaming
    ATTITUDE + LOCAL_POSITION_NED of a fixed pose at 20 Hz; records what the GCS sends."""

    def __init__(self, eta, nu) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=1)
        self.eta, self.nu = np.asarray(eta, float), np.asarray(nu, float)
        self.peer = None
        self.t0 = time.monotonic()
        self.next_tx = 0.0
        self.heartbeats: list = []
        self.manual: list = []

    def _send(self, m) -> None:
        self.sock.sendto(m.pack(self.mav), self.peer)

    def run(self, seconds: float) -> None:
        t0 = self.t0                       # time_boot_ms runs on across calls
        end = time.monotonic() + seconds
        v = Rzyx(*self.eta[3:6]) @ self.nu[:3]
        while time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65535)
                self.peer = addr
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() == "HEARTBEAT":
                        self.heartbeats.append(m)
                    elif m.get_type() == "MANUAL_CONTROL":
                        self.manual.append(m)
            except TimeoutError:
                pass
            now = time.monotonic() - t0
            if self.peer is not None and now >= self.next_tx:
                ms = int(now * 1e3)
                self._send(self.mav.heartbeat_encode(
                    mavcommon.MAV_TYPE_SUBMARINE, mavcommon.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mavcommon.MAV_MODE_FLAG_SAFETY_ARMED
                    | mavcommon.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19, 4))
                self._send(self.mav.attitude_encode(ms, *self.eta[3:6], *self.nu[3:6]))
                self._send(self.mav.local_position_ned_encode(ms, *self.eta[:3], *v))
                self.next_tx = now + 0.05


def _bridge_against_fake(tmp_path, extra: list[str], seconds: float = 4.0):
    # off the reference (the origin at the start of max-current): the controller works
    assert np.allclose(load_scenario("max-current").eta_ref(0.0), 0.0)
    fake = FakeArduSub([1.0, -0.5, 0.3, 0.02, -0.01, 0.2], [0.1, 0.0, 0.0, 0.0, 0.0, 0.01])
    stats, rec = tmp_path / "bridge.json", tmp_path / "bridge.npz"
    proc = subprocess.Popen(
        service_cmd("bridge", "--autopilot", "ardusub", "--controller", "mpc1-robust", "--scenario",
             "max-current", "--connect", f"udp://127.0.0.1:{fake.port}", "--stats-json",
             str(stats), "--record", str(rec), *extra),
        env=service_env(), stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120   # a clean clone compiles the kernels first
        while not fake.manual and time.monotonic() < deadline:
            fake.run(0.5)
        fake.run(seconds)                   # then this long of control
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    return fake, json.loads(stats.read_text()), np.load(rec)


@pytest.mark.slow
def test_bridge_speaks_to_a_fake_ardusub(tmp_path):
    fake, stats, rec = _bridge_against_fake(tmp_path, [])
    gcs = [h for h in fake.heartbeats if h.get_srcSystem() == 255]
    assert gcs and all(h.type == mavcommon.MAV_TYPE_GCS for h in gcs)
    assert len(fake.manual) >= 10
    assert all(m.get_srcSystem() == 255 and m.target == 1 and m.enabled_extensions == 0b11
               for m in fake.manual)
    # every MANUAL_CONTROL received is one the bridge computed, in order, within a count
    n = len(fake.manual)
    assert len(rec["tau"]) >= n
    tau = rec["tau"][:n]
    got = np.array([ardusub.manual_to_wrench(m, W_MAX) for m in fake.manual])
    assert np.all(np.abs(got - np.clip(tau, -W_MAX, W_MAX)) <= STEP / 2 + 1e-6)
    assert np.allclose(got, rec["applied"][:n])
    assert stats["vehicle_heartbeats"] > 0 and stats["vehicle_not_manual"] == 0
    # mpc1-robust's own limits are the default scale: on the bound is not saturation
    beyond = np.abs(rec["tau"]) > W_MAX * (1 + 1e-6)
    assert stats["saturated_cmds"] == int(beyond.any(axis=1).sum())
    assert stats["states_unpaired"] == 0


@pytest.mark.slow
def test_bridge_counts_and_flags_saturation(tmp_path):
    small = [5.0, 5.0, 5.0, 1.0, 1.0, 1.0]
    fake, stats, rec = _bridge_against_fake(
        tmp_path, ["--manual-max-wrench", ",".join(map(str, small))])
    tau, applied = rec["tau"], rec["applied"]
    over = np.abs(tau) > np.array(small) * (1 + 1e-6)
    assert over.any()
    assert stats["saturated_cmds"] == int(over.any(axis=1).sum())
    assert stats["saturated_by_axis"] == {a: int(over[:, i].sum())
                                          for i, a in enumerate("XYZKMN")}
    assert np.all(np.abs(applied) <= np.array(small) + 1e-9)   # what the vehicle gets


def test_ardusub_needs_real_time():
    r = subprocess.run(service_cmd("bridge", "--autopilot", "ardusub", "--clock", "lockstep",
                            "--controller", "mpc1", "--scenario", "max-current", "--connect",
                            f"udp://127.0.0.1:{free_port()}"),
                       env=service_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "real time only" in r.stderr


@pytest.mark.slow
def test_sitl_ardusub_docks_under_max_current(short_scenario):
    # max-current ended at 20 s instead of 30: docked well before (MPC1 is within 5 mm of the
    # reference from t = 15.6 s on, offline), the final error is over the last 5 s
    sc = short_scenario("max-current", 20.0)
    res = run_sitl(SitlOptions(clock="realtime", autopilot="ardusub", controller="mpc1",
                               scenario=str(sc)))
    fe = res["final_error"]
    assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 20.0
    ps, bs = res["services"]["plant"], res["services"]["bridge"]
    # more than 5/6 of the periods commanded (250 of 300 on the full scenario)
    assert ps["cmds_accepted"] > 5 / 6 * load_scenario(sc).n_control
    assert ps["cmds_rejected_invalid"] == 0
    assert bs["autopilot"] == "ardusub" and bs["states_unpaired"] == 0


@pytest.mark.slow
def test_plant_profile_refuses_what_an_ardusub_would_not_take(tmp_path):
    port = free_port()
    stats = tmp_path / "plant.json"
    proc = subprocess.Popen(service_cmd("plant", "--profile", "ardusub", "--scenario",
                                        "max-current",
                                 "--listen", f"udp://127.0.0.1:{port}", "--duration", "1",
                                 "--stats-json", str(stats)),
                            env=service_env(), stderr=subprocess.PIPE, text=True)
    gcs = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.2)
    seen: dict[str, list] = {}
    try:
        last_hb = 0.0
        for _ in range(300):   # say hello (1 Hz) until the plant streams to us
            if time.monotonic() - last_hb > 1.0:
                sock.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs), ("127.0.0.1", port))
                last_hb = time.monotonic()
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            for m in gcs.parse_buffer(data) or []:
                seen.setdefault(m.get_type(), []).append(m)
            if "LOCAL_POSITION_NED" in seen and "HEARTBEAT" in seen:
                break
        hb = seen["HEARTBEAT"][0]
        assert hb.type == mavcommon.MAV_TYPE_SUBMARINE and hb.custom_mode == 19
        assert hb.autopilot == mavcommon.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert "ODOMETRY" not in seen
        bad = [gcs.manual_control_encode(2, 0, 0, 500, 0, 0),          # not for us
               gcs.manual_control_encode(1, 1001, 0, 500, 0, 0),       # out of range
               gcs.manual_control_encode(1, 0, 0, 1500, 0, 0)]
        for m in bad:
            sock.sendto(m.pack(gcs), ("127.0.0.1", port))
        # the plant is up (it streams to us); this pause only keeps the refused ones apart
        # from the valid ones in the plant's log: datagrams on loopback stay in order anyway
        time.sleep(0.3)
        for _ in range(20):    # now valid ones at 10 Hz: the clock starts and the second runs out
            sock.sendto(gcs.manual_control_encode(1, 100, 0, 500, 0, 0, 0, 3, 0, 0).pack(gcs),
                        ("127.0.0.1", port))
            time.sleep(0.1)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
    s = json.loads(stats.read_text())
    assert s["cmds_wrong_target"] == 1 and s["cmds_rejected_invalid"] == 3
    assert s["cmds_accepted"] >= 5
