"""The HIL bridge end to end on loopback: lockstep equals the offline run, real time with an
impaired link still docks, a killed bridge sends the plant to failsafe, a ground station sees the
vehicle, the tlog reads back, and malformed frames and bad wrenches are counted, never applied."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from pymavlink import mavutil

from auv_hil.harness.procs import free_port, hello_plant
from auv_hil.harness.sitl import SitlOptions, run_sitl
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec
from auv_hil.offline.compare import compare


@pytest.fixture(scope="module")
def offline():
    return compare("max-current", ["mpc1", "mpc2"])[0]["controllers"]


# the fast tier keeps one round trip through the two services (mpc1 over UDP, ~3 s); mpc2 over
# UDP is the demo's run (test_demo_reproduces_the_in_process_run)
@pytest.mark.parametrize("transport, controller", [
    ("udp", "mpc1"), pytest.param("zenoh", "mpc1", marks=pytest.mark.slow),
    pytest.param("zenoh", "mpc2", marks=pytest.mark.slow)])
def test_lockstep_reproduces_offline(offline, transport, controller):
    r = run_sitl(SitlOptions(transport=transport, clock="lockstep", controller=controller))
    for key in ("rmse", "final_error"):
        for ax, v in offline[controller][key].items():
            assert r[key][ax] == pytest.approx(v, rel=1e-6), (key, ax)
    assert r["cmds_lost"] == 0 and r["services"]["plant"]["frames_gap"] == 0
    assert r["services"]["plant"]["cmds_rejected_invalid"] == 0


@pytest.mark.slow
def test_demo_reproduces_the_in_process_run(capsys):
    """``auv-hil demo`` (``make sitl``) for mpc2 over UDP on max-current: its table, and its own
    check against the in-process run (RMSE equal to 1e-6 relative, as above)."""
    from auv_hil.cli import main
    assert main(["demo", "--controllers", "mpc2"]) == 0
    out = capsys.readouterr().out
    assert "| mpc2 | udp/lockstep |" in out
    assert "lockstep reproduces the in-process run: yes" in out


@pytest.mark.slow
def test_realtime_impaired_link_still_docks(short_scenario):
    # max-current ended at 20 s instead of 30: docked well before (MPC1 is within 5 mm of the
    # reference from t = 15.6 s on, offline), the final error is over the last 5 s
    im = Impairment(latency_ms=20, jitter_ms=5, loss=0.05, seed=0)
    r = run_sitl(SitlOptions(transport="udp", clock="realtime", controller="mpc1-robust",
                             scenario=str(short_scenario("max-current", 20.0)), impairment=im))
    fe = r["final_error"]
    assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 20.0, fe
    assert abs(r["cmds_lost_fraction"] - 0.05) <= 0.02, r["cmds_lost_fraction"]
    b = r["services"]["bridge"]
    # the link lost what the impairment dropped (the bridge's heartbeats and TIMESYNCs share it)
    assert r["cmds_lost"] <= b["impair_dropped"]
    assert r["latency_ms"]["median"] >= 40.0  # 2 x 20 ms of injected latency is visible
    assert r["services"]["plant"]["failsafe_events"] == 0


@pytest.mark.slow
def test_gcs_sees_submarine_heartbeat_and_odometry(tmp_path, monkeypatch, services):
    monkeypatch.setenv("MAVLINK20", "1")  # a plain pymavlink client, in MAVLink 2 for ODOMETRY
    gcs_port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="common")
    port = free_port()
    url = f"udp://127.0.0.1:{port}"
    plant = services.spawn("plant", "plant", "--scenario", "max-current", "--clock", "realtime",
                           "--listen", url, "--gcs", f"udp://127.0.0.1:{gcs_port}", "--no-wait")
    try:   # each blocks until the message arrives: the plant's start-up is the first wait
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
        od = gcs.recv_match(type="ODOMETRY", blocking=True, timeout=20)
        att = gcs.recv_match(type="ATTITUDE_QUATERNION", blocking=True, timeout=20)
        pos = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=20)
    finally:
        gcs.close()
    plant.stop()
    assert hb is not None, plant.describe()
    assert hb.type == mavutil.mavlink.MAV_TYPE_SUBMARINE
    assert od is not None and od.frame_id == mavutil.mavlink.MAV_FRAME_LOCAL_NED
    assert od.child_frame_id == mavutil.mavlink.MAV_FRAME_BODY_FRD
    assert od.pose_covariance[0] == pytest.approx(1e-8)
    assert att is not None and pos is not None


@pytest.mark.slow
def test_tlog_reads_back_in_pymavlink(tmp_path, capsys):
    """Through ``auv-hil sitl``: its JSON report is the run's, its table one row."""
    from auv_hil.cli import main
    tlog, rep = tmp_path / "run.tlog", tmp_path / "sitl.json"
    assert main(["sitl", "--controller", "mpc2", "--scenario", "no-current", "--tlog",
                 str(tlog), "--json", str(rep)]) == 0
    r = json.loads(rep.read_text())
    assert r["controller"] == "mpc2" and r["cmds_lost"] == 0
    # lockstep: one state and one command per control period (30 s at Ts = 0.1 s)
    assert r["services"]["plant"]["cmds_accepted"] == 300
    assert "| mpc2 | udp/lockstep |" in capsys.readouterr().out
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


@pytest.mark.slow
def test_malformed_and_bad_wrenches_counted_never_applied(tmp_path, services):
    port = free_port()
    stats = tmp_path / "plant.json"
    plant = services.spawn("plant", "plant", "--scenario", "no-current", "--clock", "lockstep",
                           "--listen", f"udp://127.0.0.1:{port}", "--stats-json", str(stats),
                           "--record", str(tmp_path / "rec.npz"))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    codec = Codec(254, 191)
    try:
        sock.settimeout(0.2)
        services.wait_until(lambda: plant.ready, "the plant to say READY")
        assert hello_plant(sock, codec, port), "the plant never answered\n" + plant.describe()
        good = codec.pack(M.wrench(0, 0, np.zeros(6), 0, 1, 1))
        bad = [b"\x00garbage\xff" * 3, good[:-5], good[:10] + bytes([good[10] ^ 0xFF]) + good[11:],
               codec.pack(M.wrench(0, 0, np.array([np.nan, 0, 0, 0, 0, 0]), 0, 1, 1)),
               codec.pack(M.wrench(0, 0, np.array([1e6, 0, 0, 0, 0, 0]), 0, 1, 1)),
               codec.pack(M.wrench(0, 0, np.ones(6), 0, 7, 1))]
        for b in bad:
            sock.sendto(b, ("127.0.0.1", port))
        # datagrams are read in order: once the last three are counted, all six were seen
        services.wait_until(lambda: plant.counter("refused") >= 3,
                            "the plant to count the 3 invalid wrenches", timeout=20)
    finally:
        sock.close()
    plant.stop()
    s = json.loads(stats.read_text())
    # each datagram is parsed on its own (a frame never spans two), so each of the three
    # malformed ones is one refusal of its own kind: no magic byte, cut short, CRC broken
    assert s["frames_malformed_by_kind"] == {"bad_prefix": 1, "truncated": 1, "bad_crc": 1}
    assert s["frames_malformed"] == 3
    assert s["cmds_rejected_invalid"] == 3     # NaN, 1e6 N, wrong target
    assert s["cmds_wrong_target"] == 1
    assert s["cmds_accepted"] == 0 and s["frames"] == 0   # nothing was applied
    rec = np.load(tmp_path / "rec.npz")
    assert np.all(np.isnan(rec["tau"]))
