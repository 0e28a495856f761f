"""ArduSub's own firmware in the loop: the bridge's session with the firmware, the report's
rules (a missing estimate, a broach), the gate that holds the firmware for the bridge, and,
where the firmware is given (``AUV_HIL_ARDUSUB_SITL``), the whole loop: docking, rises and
descents, and a bridge killed mid-run."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from auv_hil.link.wire import dialect as d

FIRMWARE = os.environ.get("AUV_HIL_ARDUSUB_SITL")
needs_firmware = pytest.mark.skipif(
    not FIRMWARE or not os.access(FIRMWARE, os.X_OK),
    reason="ArduSub SITL firmware not given: set AUV_HIL_ARDUSUB_SITL to an ardusub binary "
    "(./waf configure --board sitl && ./waf sub in ArduPilot)")
# the firmware runs' speed-up target: the gate holds the firmware until the bridge answers each
# state, so the loop does not depend on it; the machine sets what is reached (2-3x when loaded)
FW_SPEEDUP = 10.0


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
    from auv_hil.harness.ardusub_report import estimator_error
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
# re-zeroed a depth sensor calibrated at the start depth); each under a 0.2 m/s current. A rise
# of 0.3 m (from 1.6 m, 15 s) was a case of its own until 2026-12-17; the 1 m rise passes
# through it, and the firmware tests had grown past their share of the suite
VERTICAL = {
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
    # (the firmware is held while the new bridge loads: it is back in control from about
    # 19 s of vehicle time on, and docked well before 40 s: 1.8 / 1.3 / 0.7 mm when measured)
    res = run_ardusub_sitl(ArduSubSitlOptions(FIRMWARE, "mpc1-robust", "bluerov2-docking",
                                              speedup=FW_SPEEDUP, duration=40.0,
                                              kill_bridge_at=8.0, restart_bridge_after=2.0))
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
    # the new bridge commanded at the scenario's 50 Hz from its start to the end
    assert bs["arm_requests"] >= 1
    assert bs["cmds_sent"] > 0.9 * 50 * (40.0 - fs["bridge_ready_at_vehicle_s"]), bs["cmds_sent"]
    _ok(res)
