"""ArduSub's own GUIDED as a baseline (``--controller ardusub-guided``), the underwater
navigation set-up (a DVL and a dock fix from the plant, as a companion computer sends them)
and the firmware campaign's cases; with the firmware (``AUV_HIL_ARDUSUB_SITL``) one short run
of GUIDED on the DVL set-up."""

from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.link.wire import dialect as d
from auv_hil.model.navigation import navigation_from_section
from auv_hil.model.scenario import load_scenario
from auv_hil.model.tomlcheck import Section

FIRMWARE = os.environ.get("AUV_HIL_ARDUSUB_SITL")
needs_firmware = pytest.mark.skipif(
    not FIRMWARE or not os.access(FIRMWARE, os.X_OK),
    reason="ArduSub SITL firmware not given: set AUV_HIL_ARDUSUB_SITL to an ardusub binary "
    "(./waf configure --board sitl && ./waf sub in ArduPilot)")


def _nav():
    return load_scenario("bluerov2-docking").navigation


# -- the data -----------------------------------------------------------------------------------
def test_the_docking_scenario_flies_on_the_dvl_with_sourced_figures():
    nav = _nav()
    assert nav.default == "dvl" and nav.fix.kind == "marker"
    for fig in (nav.dvl.rate_hz, nav.dvl.sigma, nav.dvl.max_speed, nav.fix.rate_hz,
                nav.fix.sigma, nav.fix.sigma_yaw):
        assert fig.value > 0 and fig.source
    assert "DVL A50" in nav.dvl.sigma.source


def test_a_navigation_figure_in_the_wrong_unit_is_refused_by_its_key():
    fig = {"value": 10.0, "unit": "Hz", "source": "x"}
    data = {"default": "dvl", "dvl": {"rate_hz": fig, "sigma": {**fig, "unit": "m"},
                                      "max_speed": {**fig, "unit": "m/s"}},
            "fix": {"kind": "marker", "rate_hz": fig, "sigma": {**fig, "unit": "m"},
                    "sigma_yaw": {**fig, "unit": "rad"}}}
    with pytest.raises(ConfigError, match=r"navigation\.dvl\.sigma\.unit"):
        navigation_from_section(Section(data, "f.toml", "navigation"))
    with pytest.raises(ConfigError, match="must be one of gps, dvl"):
        navigation_from_section(Section({**data, "default": "sonar"}, "f.toml", "navigation"))


# -- the sensors --------------------------------------------------------------------------------
def _frames(seconds: float, rate: int = 1200):
    return [k / rate for k in range(int(seconds * rate))]


def test_the_dvl_reads_at_its_rate_with_its_noise_and_integrates_its_interval():
    from auv_hil.sim.nav_sensors import DvlSensor
    nav = _nav()
    dvl = DvlSensor(nav.dvl, seed=3)
    x = np.zeros(12)
    x[6:9] = [0.3, -0.1, 0.05]
    reads = [dvl.read(t, x) for t in _frames(100.0) if dvl.due(t)]
    assert len(reads) == pytest.approx(100 * nav.dvl.rate_hz.value, abs=1)
    v = np.array([r[1] for r in reads])
    assert np.allclose(v.mean(0), x[6:9], atol=4 * nav.dvl.sigma.value / math.sqrt(len(v)))
    assert np.allclose(v.std(0), nav.dvl.sigma.value, rtol=0.1)
    dt, vel, dpos, _ = reads[5]
    assert dt == pytest.approx(1 / nav.dvl.rate_hz.value, abs=1e-3)
    assert np.allclose(dpos, vel * dt)
    fast = x.copy()
    fast[6] = 1.5 * nav.dvl.max_speed.value
    later = 200.0
    assert dvl.due(later) and dvl.read(later, fast) is None     # no bottom lock that fast


def test_the_fix_is_relative_to_the_local_origin_and_seeded():
    from auv_hil.sim.nav_sensors import FixSensor
    nav = _nav()
    origin = [1.0, -2.0, 0.0]
    x = np.zeros(12)
    x[:6] = [2.0, -1.0, 1.5, 0.0, 0.0, 3.1]
    a, b = (FixSensor(nav.fix, 7, origin) for _ in range(2))
    ra = [a.read(x) for t in _frames(20.0) if a.due(t)]
    rb = [b.read(x) for t in _frames(20.0) if b.due(t)]
    assert len(ra) == pytest.approx(20 * nav.fix.rate_hz.value, abs=1)
    assert all(np.array_equal(p, q) for (p, _), (q, _) in zip(ra, rb, strict=True))
    pos = np.array([p for p, _ in ra])
    assert np.allclose(pos.mean(0), [1.0, 1.0, 1.5], atol=4 * nav.fix.sigma.value / 10)
    yaw = np.array([e[2] for _, e in ra])
    assert np.all(np.abs(yaw) <= math.pi)                      # wrapped across +-pi


def test_the_companion_sends_what_ardupilot_reads():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as apm

    from plant_sim.nav_link import NavLink
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    link = NavLink(f"udp://127.0.0.1:{rx.getsockname()[1]}", _nav(), 1, [0.0, 0.0, 0.0],
                   (33.8, -118.4, 0.0))
    x = np.zeros(12)
    x[:3], x[6] = [0.5, 0.2, 1.0], 0.2
    try:
        for t in _frames(1.0):
            link.tick(t, lambda: x)
        parser = apm.MAVLink(None)
        got: dict[str, list] = {}
        while True:
            try:
                data = rx.recv(65535)
            except TimeoutError:
                break
            for m in parser.parse_buffer(data) or []:
                got.setdefault(m.get_type(), []).append(m)
    finally:
        link.close()
        rx.close()
    assert len(got["VISION_POSITION_DELTA"]) == link.counts["dvl_msgs"] == 10
    assert len(got["VISION_POSITION_ESTIMATE"]) == link.counts["fix_msgs"] == 5
    assert got["SET_GPS_GLOBAL_ORIGIN"][0].latitude == 338000000
    delta = got["VISION_POSITION_DELTA"][3]
    assert delta.time_delta_usec == 100000 and delta.confidence == 100
    assert delta.position_delta[0] == pytest.approx(0.02, abs=1e-3)     # 0.2 m/s for 0.1 s
    fix = got["VISION_POSITION_ESTIMATE"][2]
    assert (fix.x, fix.y, fix.z) == pytest.approx((0.5, 0.2, 1.0), abs=0.03)
    assert math.isnan(fix.covariance[0])                   # the firmware's VISO_*_M_NSE


def test_a_loop_that_skips_ticks_knows_the_next_frame_it_must_tick():
    """The plant's compiled loop steps frames without calling tick() and must stop at the frame
    a DVL reading, a fix or the origin is due: next_due() is None before the first tick, then
    the earliest of the three, and tick() there sends it."""
    from plant_sim.nav_link import NavLink
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    link = NavLink(f"udp://127.0.0.1:{rx.getsockname()[1]}", _nav(), 1, [0.0, 0.0, 0.0],
                   (33.8, -118.4, 0.0))
    x = np.zeros(12)
    try:
        assert link.next_due() is None
        link.tick(10.0, lambda: x)
        due = link.next_due()
        assert due == pytest.approx(10.1)            # the DVL's 10 Hz comes first
        link.tick(due - 0.004, lambda: x)             # a frame before it: nothing new
        assert link.counts["dvl_msgs"] == 1 and link.next_due() == pytest.approx(due)
        link.tick(due, lambda: x)
        assert link.counts["dvl_msgs"] == 2 and link.next_due() > due
    finally:
        link.close()
        rx.close()


def test_the_dvl_set_up_switches_the_estimator_to_external_nav():
    from auv_hil.harness.ardusub_firmware import firmware_params, nav_params
    assert nav_params("gps") == {}
    p = nav_params("dvl", _nav())
    assert p["GPS1_TYPE"] == 0 and p["VISO_TYPE"] == 1
    assert (p["EK3_SRC1_POSXY"], p["EK3_SRC1_VELXY"], p["EK3_SRC1_POSZ"]) == (6, 6, 1)
    assert p["VISO_POS_M_NSE"] == _nav().fix.sigma.value
    assert p["EK3_VIS_VERR_MIN"] == _nav().dvl.sigma.value     # the DVL's, not a 0.05 floor
    from dataclasses import replace
    nav = _nav()
    still = replace(nav, dvl=replace(nav.dvl, sigma=replace(nav.dvl.sigma, value=0.0)))
    assert nav_params("dvl", still)["EK3_VIS_VERR_MIN"] > 0    # a noiseless DVL: never R = 0
    assert firmware_params(2, {"VISO_TYPE": 0}, p)["VISO_TYPE"] == 0    # the user's wins
    with pytest.raises(ConfigError, match="no \\[navigation\\]"):
        nav_params("dvl", None)


# -- GUIDED -------------------------------------------------------------------------------------
def test_the_guided_target_is_a_local_position_and_heading():
    from auv_hil.link.wire.ardusub import position_target
    m = position_target(1, 1234, np.array([1.0, -2.0, 0.5]), 0.7)
    mav = d.MAVLink(None, 255, 190)
    back = mav.parse_buffer(m.pack(mav))[0]
    assert back.coordinate_frame == d.MAV_FRAME_LOCAL_NED and back.target_system == 1
    assert (back.x, back.y, back.z, back.yaw) == pytest.approx((1.0, -2.0, 0.5, 0.7))
    mask = back.type_mask
    assert mask & 0b111 == 0 and mask & (1 << 10) == 0           # position and yaw used
    assert mask & 0b1_1111_1000 == 0b1_1111_1000 and mask & (1 << 11)   # the rest ignored


def test_the_session_arms_in_manual_then_asks_for_guided():
    from bridge.ardusub_session import ArduSubSession
    s = ArduSubSession(1, 255, mode=4)
    mav = d.MAVLink(None, 1, 1)

    def feed(m) -> None:
        s.on_message(mav.parse_buffer(m.pack(mav))[0])

    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81, 19, 4, 3))   # MANUAL, disarmed
    feed(d.MAVLink_param_value_message(b"MAV_GCS_SYSID", 255, 2, 1, 0))
    feed(d.MAVLink_param_value_message(b"JS_GAIN_DEFAULT", 0.5, 9, 1, 0))
    feed(d.MAVLink_local_position_ned_message(15000, 0, 0, 0, 0, 0, 0))
    cmds = [m for m in s.outgoing() if m.get_type() == "COMMAND_LONG"]
    assert [m.command for m in cmds if m.command != d.MAV_CMD_SET_MESSAGE_INTERVAL] == [
        d.MAV_CMD_COMPONENT_ARM_DISARM]
    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81 | 128, 19, 4, 3))  # armed
    assert "not GUIDED" in s.waiting_for()
    s._last_req.clear()
    mode = [m for m in s.outgoing() if m.get_type() == "COMMAND_LONG"
            and m.command == d.MAV_CMD_DO_SET_MODE]
    assert mode and mode[0].param2 == 4
    feed(d.MAVLink_heartbeat_message(d.MAV_TYPE_SUBMARINE, 3, 81 | 128, 4, 4, 3))
    assert s.waiting_for() is None


def test_guided_is_ardusubs_own_and_needs_the_ardusub_link():
    from bridge.config import BridgeConfig
    cfg = BridgeConfig(controller="ardusub-guided", connect="udp://127.0.0.1:14550",
                       scenario="bluerov2-docking")
    with pytest.raises(ConfigError, match="needs --autopilot ardusub"):
        cfg.validate()
    BridgeConfig(controller="ardusub-guided", connect="udp://127.0.0.1:14550",
                 scenario="bluerov2-docking", autopilot="ardusub").validate()


# -- the campaign's cases -----------------------------------------------------------------------
def test_the_campaign_cases_cover_the_bluerov2_envelope_and_never_aim_shallow(tmp_path):
    from auv_hil.harness import ardusub_campaign as fc
    pts = fc.cases(32, seed=0)
    assert pts == fc.cases(32, seed=0) and pts != fc.cases(32, seed=1)
    for c in pts:
        assert abs(c["ref_x"]) <= 3 and abs(c["ref_y"]) <= 3 and 0.5 <= c["depth0"] <= 5
        assert c["ref_z"] >= fc.MIN_DEPTH and abs(c["ref_z"] - c["depth0"]) <= 1 + 1e-9
        assert -math.pi < c["ref_psi"] <= math.pi and 0 <= c["current"] <= 0.3
    assert min(c["depth0"] + c["ref_dz"] for c in pts) < fc.MIN_DEPTH   # clipping is used
    p = tmp_path / "case.toml"
    p.write_text(fc.case_toml("bluerov2-docking", pts[4], 4))
    sc = load_scenario(p)
    assert sc.ref_etas[-1][2] == pytest.approx(pts[4]["ref_z"]) and sc.navigation is not None
    assert np.linalg.norm(sc.current.velocity) == pytest.approx(pts[4]["current"])
    assert sc.duration_s == pytest.approx(fc.duration(pts[4]), abs=1e-3) and sc.Ts == 0.02


# -- with the firmware: one short GUIDED run on the DVL set-up -----------------------------------
@pytest.mark.slow
@needs_firmware
def test_guided_on_the_dvl_set_up_holds_the_estimate_within_10_mm():
    """20 s of vehicle time (the estimator is on external nav about 4 s after boot; the last
    5 s are judged). At 15 s one suite run at load found no estimate in that window, for a
    reason it did not record; a missing estimate now fails with its reason."""
    from auv_hil.harness.ardusub_sitl import ArduSubSitlOptions, run_ardusub_sitl
    r = run_ardusub_sitl(ArduSubSitlOptions(FIRMWARE, controller="ardusub-guided",
                                            scenario="bluerov2-docking", duration=20.0,
                                            speedup=10.0))
    assert r["navigation"] == "dvl" and not r["diverged"]
    assert any("using external nav data" in e for _, e in r["firmware_events"])
    relay = r["services"]["relay"]
    assert relay["position_targets"] > 0 and relay["manual_control"] == 0
    assert relay["from_companion"] > 0
    ee = r["estimator_error"]
    assert r["estimator_missing"] is None, (r["estimator_missing"], r["firmware_events"])
    assert max(ee["x_mm"], ee["y_mm"], ee["z_mm"]) <= 10.0, ee


def test_two_sessions_never_hold_the_same_firmware_instance():
    from auv_hil.harness.ardusub_firmware import InstanceLock
    a = InstanceLock(150)
    b = InstanceLock(150)
    try:
        assert a.instance != b.instance and a.instance >= 150
    finally:
        a.release()
        b.release()
    c = InstanceLock(150)
    try:
        assert c.instance == a.instance           # released: free again
    finally:
        c.release()
