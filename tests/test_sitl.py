"""The HIL bridge end to end on loopback: lockstep equals the offline run, real time with an
impaired link still docks, a killed bridge sends the plant to failsafe, a ground station sees the
vehicle, the tlog reads back, and malformed frames and bad wrenches are counted, never applied."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
from pymavlink import mavutil

from auv_hil.harness.procs import free_port, hello_plant, service_cmd, service_env
from auv_hil.harness.sitl import SitlOptions, run_sitl
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec
from auv_hil.offline.compare import compare


@pytest.fixture(scope="module")
def offline():
    return compare("max-current", ["mpc1", "mpc2"])[0]["controllers"]


@pytest.mark.parametrize("transport", ["udp", "zenoh"])
@pytest.mark.parametrize("controller", ["mpc1", "mpc2"])
def test_lockstep_reproduces_offline(offline, transport, controller):
    r = run_sitl(SitlOptions(transport=transport, clock="lockstep", controller=controller))
    for key in ("rmse", "final_error"):
        for ax, v in offline[controller][key].items():
            assert r[key][ax] == pytest.approx(v, rel=1e-6), (key, ax)
    assert r["cmds_lost"] == 0 and r["services"]["plant"]["frames_gap"] == 0
    assert r["services"]["plant"]["cmds_rejected_invalid"] == 0


def test_realtime_impaired_link_still_docks():
    im = Impairment(latency_ms=20, jitter_ms=5, loss=0.05, seed=0)
    r = run_sitl(SitlOptions(transport="udp", clock="realtime", controller="mpc1-robust",
                             impairment=im))
    fe = r["final_error"]
    assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 20.0, fe
    assert abs(r["cmds_lost_fraction"] - 0.05) <= 0.02, r["cmds_lost_fraction"]
    b = r["services"]["bridge"]
    # the link lost what the impairment dropped (the bridge's heartbeats and TIMESYNCs share it)
    assert r["cmds_lost"] <= b["impair_dropped"]
    assert r["latency_ms"]["median"] >= 40.0  # 2 x 20 ms of injected latency is visible
    assert r["services"]["plant"]["failsafe_events"] == 0


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(service_cmd(*args), env=service_env(), stderr=subprocess.PIPE,
                            text=True)


def test_killed_bridge_sends_plant_to_failsafe_and_restart_resumes(tmp_path):
    port = free_port()
    url = f"udp://127.0.0.1:{port}"
    stats = tmp_path / "plant.json"
    plant = _spawn("plant", "--scenario", "max-current", "--clock", "realtime", "--listen", url,
                   "--stats-json", str(stats), "--record", str(tmp_path / "rec.npz"))
    bridge_args = ("bridge", "--controller", "mpc1-robust", "--connect", url, "--scenario",
                   "max-current", "--clock", "realtime")
    b1 = _spawn(*bridge_args)
    time.sleep(9.0)
    b1.send_signal(signal.SIGKILL)
    b1.wait()
    time.sleep(2.0)
    b2 = _spawn(*bridge_args)
    try:
        plant.wait(timeout=90)
    finally:
        b2.send_signal(signal.SIGTERM)
        b2.wait(timeout=20)
    s = json.loads(stats.read_text())
    assert s["failsafe_events"] == 1, s["failsafe_periods"]  # one outage, control resumed
    first = s["failsafe_periods"][0]
    assert first["enter_s"] - first["last_cmd_s"] <= 0.5 + 0.01 + 0.02  # timeout + 1 step
    assert first["exit_s"] is not None  # commands came back
    assert s["cmds_rejected_invalid"] == 0
    rec = np.load(tmp_path / "rec.npz")
    z, t = rec["x"][:, 2], rec["t"]
    during = (t > first["enter_s"]) & (t < first["exit_s"])
    after = t > first["exit_s"] + 2.0
    assert z[during].min() < -0.05        # in failsafe the buoyant hull rose
    # under control again: held near the target depth (left alone it rises past 5 m)
    assert np.abs(z[after]).max() < 1.5


def test_gcs_sees_submarine_heartbeat_and_odometry(tmp_path, monkeypatch):
    monkeypatch.setenv("MAVLINK20", "1")  # a plain pymavlink client, in MAVLink 2 for ODOMETRY
    gcs_port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="common")
    port = free_port()
    url = f"udp://127.0.0.1:{port}"
    plant = _spawn("plant", "--scenario", "max-current", "--clock", "realtime", "--listen", url,
                   "--gcs", f"udp://127.0.0.1:{gcs_port}", "--no-wait")
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
        od = gcs.recv_match(type="ODOMETRY", blocking=True, timeout=20)
        att = gcs.recv_match(type="ATTITUDE_QUATERNION", blocking=True, timeout=20)
        pos = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=20)
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=20)
        gcs.close()
    assert hb is not None and hb.type == mavutil.mavlink.MAV_TYPE_SUBMARINE
    assert od is not None and od.frame_id == mavutil.mavlink.MAV_FRAME_LOCAL_NED
    assert od.child_frame_id == mavutil.mavlink.MAV_FRAME_BODY_FRD
    assert od.pose_covariance[0] == pytest.approx(1e-8)
    assert att is not None and pos is not None


def test_tlog_reads_back_in_pymavlink(tmp_path):
    tlog = tmp_path / "run.tlog"
    run_sitl(SitlOptions(transport="udp", clock="lockstep", controller="mpc2",
                         scenario="no-current", tlog=str(tlog)))
    m = mavutil.mavlink_connection(str(tlog), dialect="common")
    types: dict[str, int] = {}
    while (msg := m.recv_match()) is not None:
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
    assert types.get("ODOMETRY", 0) >= 300
    assert types.get("HEARTBEAT", 0) >= 1
    # our wrench (id 50000) is outside 'common': pymavlink sees it as unknown, the framing reads
    assert types.get("UNKNOWN_50000", 0) + types.get("BAD_DATA", 0) >= 300
    # with our dialect the wrenches decode
    from pymavlink.mavutil import mavlogfile
    own = mavlogfile(str(tlog))
    own.mav = d.MAVLink(own, srcSystem=255)
    own.mav.robust_parsing = True
    n = 0
    while (msg := own.recv_match(type="AUV_WRENCH")) is not None:
        n += 1
    assert n >= 300


def test_malformed_and_bad_wrenches_counted_never_applied(tmp_path):
    port = free_port()
    stats = tmp_path / "plant.json"
    plant = _spawn("plant", "--scenario", "no-current", "--clock", "lockstep", "--listen",
                   f"udp://127.0.0.1:{port}", "--stats-json", str(stats), "--record",
                   str(tmp_path / "rec.npz"))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10)
    codec = Codec(254, 191)
    try:
        sock.settimeout(0.2)
        assert hello_plant(sock, codec, port), "the plant never answered"
        good = codec.pack(M.wrench(0, 0, np.zeros(6), 0, 1, 1))
        bad = [b"\x00garbage\xff" * 3, good[:-5], good[:10] + bytes([good[10] ^ 0xFF]) + good[11:],
               codec.pack(M.wrench(0, 0, np.array([np.nan, 0, 0, 0, 0, 0]), 0, 1, 1)),
               codec.pack(M.wrench(0, 0, np.array([1e6, 0, 0, 0, 0, 0]), 0, 1, 1)),
               codec.pack(M.wrench(0, 0, np.ones(6), 0, 7, 1))]
        for b in bad:
            sock.sendto(b, ("127.0.0.1", port))
        time.sleep(1.0)
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=20)
        sock.close()
    s = json.loads(stats.read_text())
    assert s["frames_malformed"] >= 2          # garbage, truncated, flipped CRC
    assert s["cmds_rejected_invalid"] == 3     # NaN, 1e6 N, wrong target
    assert s["cmds_wrong_target"] == 1
    assert s["cmds_accepted"] == 0 and s["frames"] == 0   # nothing was applied
    rec = np.load(tmp_path / "rec.npz")
    assert np.all(np.isnan(rec["tau"]))
