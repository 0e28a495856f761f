"""Streamed and moving targets: the reference continues from the planned state and follows the
target with its velocity fed forward (``controllers.follow``, ``controllers.target_motion``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_hil.controllers.follow import Follower
from auv_hil.controllers.target_motion import TargetMotion

SPEED = np.array([0.4, 0.4, 0.4, 0.2, 0.2, 0.2])
ACCEL = np.array([0.1, 0.1, 0.1, 0.05, 0.05, 0.05])
TS = 0.1


def _follow(target, n: int, rate_hz: float = 10.0, start=(0.0,) * 6):
    """Stream ``target(t)`` (6,) at ``rate_hz`` into a Follower stepped at TS; the reference's
    poses and velocities at the control instants."""
    f = Follower(0.0, start, np.zeros(6), SPEED, ACCEL, TS)
    tm = TargetMotion()
    every = int(round(1.0 / (rate_hz * TS)))
    rs, vs, rels = [], [], []
    for k in range(n):
        t = k * TS
        f.advance(t)
        if k % every == 0:
            tm.arrive(t, target(t))
            f.set_target(t, target(t), tm.velocity(t))
        else:
            f.set_target(tm.t_last, target(tm.t_last), tm.velocity(t))
        rs.append(f.r.copy())
        vs.append(f.rd.copy())
        rels.append(f.rel.copy())
    _follow.rel = np.array(rels)      # the catching-up velocity, for the limits
    return np.array(rs), np.array(vs)


def test_a_constant_velocity_target_is_followed_with_no_steady_error():
    v = np.array([0.2, -0.1, 0.02, 0, 0, 0.05])
    rs, vs = _follow(lambda t: v * t, 300)
    t = np.arange(300) * TS
    err = rs - v * t[:, None]
    assert np.abs(err[150:]).max() < 1e-9                    # after 15 s: on the target
    assert np.abs(vs[150:] - v).max() < 1e-9
    # the catching up (the velocity relative to the target's) within the approach's limits
    rel = _follow.rel
    assert np.all(np.abs(rel) <= SPEED + 1e-12)
    assert np.all(np.abs(np.diff(rel, axis=0)) <= ACCEL * TS + 1e-12)


def test_an_accelerating_target_is_followed_exactly():
    """A target on the reference with a constant acceleration: the reference moves with it to
    rounding (each step by the target's mean velocity over the step), and never catches up."""
    a = np.array([0.05, -0.02, 0.3, 0.0, 0.0, 0.01])
    v0 = np.array([0.1, 0.0, -0.2, 0.0, 0.0, 0.02])
    f = Follower(0.0, np.zeros(6), v0, SPEED, ACCEL, TS, target_velocity=v0)
    f.set_target(0.0, np.zeros(6), v0, a)
    for k in range(1, 50):
        f.advance(k * TS)
        t = k * TS
        np.testing.assert_allclose(f.r, v0 * t + 0.5 * a * t * t, rtol=0, atol=1e-12)
    assert np.abs(f.rel).max() < 1e-12


def test_a_far_still_target_is_approached_at_the_limits_without_overshoot():
    goal = np.array([8.0, -6.0, 1.5, 0, 0, 1.0])
    rs, vs = _follow(lambda t: goal, 600, rate_hz=1.0)
    assert np.abs(rs[-1] - goal).max() < 1e-9 and np.abs(vs[-1]).max() < 1e-12
    assert np.abs(vs[:, 0]).max() == pytest.approx(SPEED[0])   # it did cruise at the limit
    # monotone to within one step's braking (a dt^2: the discrete braking law stops within a
    # fraction of a step, 0.1 mm here on a 1.5 m move), so no overshoot to speak of
    for i in range(6):
        d = np.diff(rs[:, i]) * np.sign(goal[i] or 1.0)
        assert np.all(d >= -ACCEL[i] * TS * TS)


def test_angles_go_the_short_way_across_the_seam():
    goal = np.array([0, 0, 0, 0, 0, -3.0])
    rs, _ = _follow(lambda t: goal, 200, start=np.array([0, 0, 0, 0, 0, 3.0]))
    assert rs[:, 5].min() >= 3.0 - 1e-12                      # up through pi, the short way
    assert np.all(np.diff(rs[:, 5]) >= -ACCEL[5] * TS * TS)
    assert math.remainder(rs[-1, 5] - goal[5], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_target_motion_estimates_holds_and_restarts():
    tm = TargetMotion()
    v = np.array([0.2, 0.1, 0.02, 0.0, 0.0, 0.3])
    start = np.array([0, 0, 0, 0, 0, 3.0])
    for k in range(30):                                       # 10 Hz, through the yaw seam
        pose = start + v * 0.1 * k
        pose[5] = math.remainder(pose[5], 2 * math.pi)
        tm.arrive(0.1 * k, pose)
    assert np.allclose(tm.velocity(2.9), v, atol=1e-3)
    assert np.allclose(tm.velocity(2.9 + 0.2), v, atol=1e-3)  # between samples: still moving
    assert not tm.velocity(2.9 + 0.3).any()                   # 2.5 intervals silent: held
    tm.arrive(10.0, start)                                    # after a long gap: a new stream
    assert not tm.velocity(10.0).any()
    tm.arrive(10.1, start, velocity=np.full(6, 0.05))         # the operator's velocity wins
    assert np.allclose(tm.velocity(10.1), 0.05)


def test_an_operators_velocities_give_the_acceleration_at_the_newest_pose():
    """With the velocity given, the acceleration is the slope at the newest pose of the
    parabola through the last three velocities: exact on a constant acceleration (also when
    the intervals differ), and on time on a sinusoid, where the difference of the last two is
    half an interval late."""
    tm = TargetMotion()
    a = np.array([0.1, -0.2, 0.3, 0.0, 0.01, -0.02])
    for t in (0.0, 0.1, 0.2, 0.32, 0.41):
        tm.arrive(t, a * t * t / 2, velocity=a * t)
    assert np.allclose(tm.acceleration(0.41), a, atol=1e-12)
    w, tm = 2 * math.pi * 0.2, TargetMotion()
    err, lag = [], []
    for k in range(60):
        t = 0.1 * k
        tm.arrive(t, np.array([0, 0, 0.3 * math.sin(w * t), 0, 0, 0]),
                  velocity=np.array([0, 0, 0.3 * w * math.cos(w * t), 0, 0, 0]))
        if k >= 3:
            truth = -0.3 * w * w * math.sin(w * t)
            err.append(tm.acceleration(t)[2] - truth)
            lag.append(-0.3 * w * w * math.sin(w * (t - 0.05)) - truth)
    assert np.sqrt(np.mean(np.square(err))) < 0.2 * np.sqrt(np.mean(np.square(lag)))


def test_the_target_filter_is_filterpys_kalman_filter_with_the_same_model():
    """target_motion writes its constant-velocity filter out (one 2x2 covariance for the six
    axes); filterpy's KalmanFilter on the 12-state model gives the same velocities, here over
    an irregular, noisy stream (gaps 0.02-0.9 s) that crosses the yaw seam."""
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    from auv_hil.controllers import target_motion as m

    rng = np.random.default_rng(3)
    kf = KalmanFilter(dim_x=12, dim_z=6)
    tm = TargetMotion()
    t, pose = 0.0, np.array([1.0, -2.0, 0.5, 0.0, 0.1, 3.1])
    v = np.array([0.2, -0.1, 0.05, 0.01, -0.02, 0.4])
    for k in range(60):
        if k:
            dt = float(rng.uniform(0.02, 0.9))
            t += dt
            pose = pose + v * dt + rng.normal(0, 2e-3, 6)
            pose[5] = math.remainder(pose[5], 2 * math.pi)
            kf.F = np.kron(np.eye(6), np.array([[1.0, dt], [0.0, 1.0]]))
            kf.Q = np.kron(np.eye(6), Q_discrete_white_noise(2, dt, m.ACCEL_SIGMA ** 2))
            kf.predict()
            z = pose.copy()
            z[3:] += 2 * math.pi * np.round((kf.x[0::2, 0][3:] - z[3:]) / (2 * math.pi))
            kf.update(z.reshape(6, 1))
        else:
            kf.x = np.zeros((12, 1))
            kf.x[0::2, 0] = pose
            kf.P = np.kron(np.eye(6), np.diag([m.POSITION_SIGMA ** 2, 1.0]))
            kf.H = np.kron(np.eye(6), np.array([[1.0, 0.0]]))
            kf.R = m.POSITION_SIGMA ** 2 * np.eye(6)
        tm.arrive(t, pose)
        if k:
            assert np.allclose(tm.filtered_velocity(t), kf.x[1::2, 0], rtol=1e-9,
                               atol=1e-12), k
    assert np.allclose(tm.velocity(t), v, atol=0.05)


def _heave_velocity_errors(noise: float, freq: float, seed: int = 0):
    """RMS velocity error (m/s) of a 0.3 m heave at ``freq`` Hz streamed at 10 Hz with white
    pose noise ``noise`` (m): the velocity the follower gets (lag-corrected), and the filter's
    own."""
    rng, tm, w = np.random.default_rng(seed), TargetMotion(), 2 * math.pi * freq
    corrected, filtered = [], []
    for k in range(400):
        t = 0.1 * k
        tm.arrive(t, np.array([0, 0, 0.3 * math.sin(w * t) + rng.normal(0, noise), 0, 0, 0]))
        if k >= 100:
            truth = 0.3 * w * math.cos(w * t)
            corrected.append(tm.velocity(t)[2] - truth)
            filtered.append(tm.filtered_velocity(t)[2] - truth)
    return np.sqrt(np.mean(np.square(corrected))), np.sqrt(np.mean(np.square(filtered)))


def test_the_filters_lag_is_taken_out_where_the_target_manoeuvres_and_not_on_noise():
    """From positions alone, the velocity is the filter's plus its steady-state lag times the
    target's acceleration, weighted by the innovations' correlation:

    * exact poses of a 0.2 Hz heave: the filter alone lags it by 0.62 of a sample (20.8 mm/s
      RMS); corrected, the error is a tenth of that (measured 1.5 mm/s);
    * a dock drifting at constant velocity, its poses with 1 mm of white noise: the filter's
      innovations are not correlated, nothing is added, the noise is the filter's own
      (measured equal to 4 digits; the correction unweighted passed 2.5x);
    * the same heave with that noise: within 5 % of the filter's alone (measured 20.3 against
      23.0 mm/s);
    * the acceleration is estimated from the filter's own velocities, not the corrected ones
      (fed back, the correction drove itself: 21 % of the tracking runs diverged)."""
    corrected, filtered = _heave_velocity_errors(0.0, 0.2)
    assert filtered > 0.015 and corrected < 0.1 * filtered
    rng, tm, v = np.random.default_rng(1), TargetMotion(), np.array([0.2, -0.1, 0.02, 0, 0, 0])
    err_c, err_f = [], []
    for k in range(400):
        tm.arrive(0.1 * k, v * 0.1 * k + np.r_[rng.normal(0, 1e-3, 3), 0, 0, 0])
        if k >= 100:
            err_c.append(tm.velocity(0.1 * k)[:3] - v[:3])
            err_f.append(tm.filtered_velocity(0.1 * k)[:3] - v[:3])
    assert np.sqrt(np.mean(np.square(err_c))) < 1.05 * np.sqrt(np.mean(np.square(err_f)))
    corrected, filtered = _heave_velocity_errors(1e-3, 0.2)
    assert corrected < 1.05 * filtered
    tm, twin, w = TargetMotion(), TargetMotion(), 2 * math.pi * 0.2
    for k in range(60):                    # the same poses, with the operator's velocities
        t = 0.1 * k
        pose = np.array([0, 0, 0.3 * math.sin(w * t), 0, 0, 0])
        tm.arrive(t, pose)
        if k:
            twin.arrive(t, pose, velocity=tm.filtered_velocity(t))
    assert np.allclose(tm.acceleration(t), twin.acceleration(t), atol=1e-12)


@pytest.mark.slow
def test_mpc1_robust_follows_a_moving_dock_and_docks_when_it_stops(naminow):
    """A dock moving 0.2 m/s in x for 30 s, its pose scheduled every 0.5 s (2 Hz), under the
    paper's maximum current: before, each new target restarted the plan from rest (peak error
    4.9 m, RMSE 2.3 m). Now, after 15 s of following the RMS error against the dock's motion is
    below 1 mm, and 10 s after it stops the vehicle is docked within 5 mm."""
    from auv_hil.controllers import make_controller
    from auv_hil.model.scenario import load_scenario
    from auv_hil.offline.closed_loop import run_closed_loop

    base = load_scenario("max-current")
    times = np.arange(0.0, 30.0 + 1e-9, 0.5)
    etas = np.zeros((len(times), 6))
    etas[:, 0] = 0.2 * times
    sc = base.with_(duration_s=45.0, ref_times=times, ref_etas=etas)
    log = run_closed_loop(sc, naminow, make_controller("mpc1-robust", naminow, sc.Ts))
    dock = np.minimum(0.2 * log.t, 6.0)
    err = np.hypot(log.x[:, 0] - dock, np.hypot(log.x[:, 1], log.x[:, 2]))
    following = (log.t >= 15.0) & (log.t <= 30.0)
    assert np.sqrt(np.mean(err[following] ** 2)) < 1e-3
    assert err[log.t >= 40.0].max() < 5e-3
    assert np.abs(log.x[:, 3:5]).max() < 0.5


_MOVING = """
name = "moving-dock"
vehicle = "naminow-d"
duration_s = 40.0
Ts = 0.1
origin_depth = 10.0

[[reference]]
t = 0.0
eta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[[motion]]
kind = "circle"
radius_m = 4.0
speed_mps = 0.2
turn = "left"
heading = "tangent"
course_rad = 3.0
start_s = 5.0

[[motion]]
kind = "heave"
amplitude_m = 0.3
frequency_hz = 0.1
"""


def test_scenario_motions_move_the_target_and_give_its_velocity(tmp_path):
    from auv_hil.errors import ConfigError
    from auv_hil.model.scenario import load_scenario

    path = tmp_path / "moving.toml"
    path.write_text(_MOVING)
    sc = load_scenario(path)
    # before the circle starts the dock already faces its course (no jump in yaw at the start)
    assert np.allclose(sc.eta_ref(0.0), [0, 0, 0, 0, 0, 3.0])
    # the circle: radius 4 m at 0.2 m/s is a turn of 0.05 rad/s, heading on the tangent
    th = -0.05 * 20.0
    p = sc.eta_ref(25.0)
    assert p[5] == pytest.approx(math.remainder(3.0 + th, 2 * math.pi))
    # the velocity is the analytic one: the finite difference of the pose agrees
    for t in (7.0, 13.3, 31.0):
        h = 1e-6
        fd = (sc.eta_ref(t + h) - sc.eta_ref(t - h)) / (2 * h)
        fd[5] = math.remainder(fd[5] * 2 * h, 2 * math.pi) / (2 * h)
        assert np.allclose(fd, sc.ref_velocity(t), atol=1e-6)
    assert abs(sc.ref_velocity(7.0)[5]) == pytest.approx(0.05)
    # the distance from the circle's centre stays the radius
    c = sc.eta_ref(5.0)[:2] + 4.0 * np.array([math.cos(3.0 - math.pi / 2),
                                              math.sin(3.0 - math.pi / 2)])
    for t in np.linspace(5, 40, 15):
        assert np.hypot(*(sc.eta_ref(t)[:2] - c)) == pytest.approx(4.0, abs=1e-9)
    path.write_text(_MOVING.replace('kind = "heave"', 'kind = "wobble"'))
    with pytest.raises(ConfigError, match="motion"):
        load_scenario(path)
    path.write_text(_MOVING.replace("radius_m = 4.0", "radius_m = -4.0"))
    with pytest.raises(ConfigError, match="radius_m"):
        load_scenario(path)


def test_the_tracking_sample_covers_its_stated_ranges():
    from auv_hil.offline import tracking as tr

    motions = tr.sample(60, seed=3)
    assert [k for k, _ in motions[:3]] == list(tr.KINDS)
    for kind, p in motions:
        assert math.hypot(p["current_u"], p["current_v"]) <= 0.5 + 1e-12
        assert -math.pi <= p["psi"] <= math.pi
        if kind == "line":
            assert 0.05 - 1e-12 <= math.sqrt(p["vx"] ** 2 + p["vy"] ** 2 + p["vz"] ** 2) <= 0.3
        elif kind == "circle":
            assert 2.0 <= p["radius"] <= 10.0 and 0.1 <= p["speed"] <= 0.3
            assert p["psi"] == p["course"]                   # the heading on the tangent
        else:
            assert p["amplitude"] == 0.3 and 0.05 <= p["frequency"] <= 0.2
    assert tr.sample(6, seed=3) != tr.sample(6, seed=4)


@pytest.mark.slow
def test_tracking_campaign_runs_and_judges_on_the_true_motion():
    """Three docks (a line, a circle, a heave) with the velocity given and from the poses:
    mpc1-robust follows each within the campaign's goals (5 mm / 3 mrad given, 10 mm / 5 mrad
    from the poses at 10 Hz) and docks when it stops."""
    from auv_hil.offline import tracking as tr

    runs = tr.execute(tr.build_cases(3, ["mpc1-robust"], scenarios=("max-current",)), 2)
    assert len(runs) == 6 and {r["kind"] for r in runs} == set(tr.KINDS)
    for r in runs:
        assert not r["diverged"] and r["peak_tilt_ok"]
        limit = (5.0, 3.0) if r["mode"] == "given" else (10.0, 5.0)
        assert r["rms_pos_mm"] < limit[0] and r["rms_yaw_mrad"] < limit[1], r
        assert max(r["final_error"][a] for a in ("x_mm", "y_mm", "z_mm")) < 5.0
    rows = tr.summarise(runs)
    assert {(s["mode"], s["n"]) for s in rows} == {("given", 3), ("positions", 3)}
    assert "| max-current | given | mpc1-robust | 3 |" in tr.table(rows)


def test_a_clock_that_jumps_ahead_puts_the_reference_on_the_target_at_once():
    """A state stamped a day later (a fuzzed or restarted vehicle clock) is one jump, not a
    day of control periods (the fuzzed bridge hung in that loop)."""
    from auv_hil.controllers.follow import MAX_GAP_S

    f = Follower(0.0, np.zeros(6), np.zeros(6), SPEED, ACCEL, TS)
    f.set_target(0.0, np.array([1.0, 0, 0, 0, 0, 0]), np.array([0.1, 0, 0, 0, 0, 0]))
    f.advance(86400.0)
    assert f.t == 86400.0
    assert f.r[0] == pytest.approx(1.0 + 0.1 * 86400.0) and not f.rel.any()
    f.advance(86400.0 + MAX_GAP_S / 2)                # a normal gap is stepped through
    assert f.r[0] == pytest.approx(1.0 + 0.1 * (86400.0 + MAX_GAP_S / 2), abs=1e-6)


@pytest.mark.parametrize("stamped_from", [6, None])
def test_a_stream_whose_targets_start_coming_with_their_send_time_stays_smooth(stamped_from):
    """The bridge times its first targets at the step that saw them, and from its first TIMESYNC
    reply on at the time they were sent, here 90 ms before the step. The stream is still one
    motion: the reference accelerates within the approach's limit and the target's estimated
    acceleration stays near its true 0 (taken as a 9 ms gap, it was a 5 m/s^2 lurch, 800 N
    and a 0.2 rad roll). ``None``: never stamped, the same reference."""
    from auv_hil.controllers import make_controller
    from auv_hil.model.dynamics import Model
    from auv_hil.model.vehicle import load_vehicle

    model = Model.from_vehicle(load_vehicle("naminow-d"))
    c = make_controller("mpc1-robust", model, TS)
    v = np.array([0.2, 0.1, 0.02, 0.0, 0.0, 0.0])
    eta, xs, accels = np.zeros(6), [], []
    for k in range(30):
        t = k * TS + 0.006
        sent = t - 0.09
        c.target_time = None if stamped_from is None or k < stamped_from else sent
        r = c.reference(t, eta, v * max(sent - 0.3, 0.0) if k >= 4 else np.zeros(6))
        xs.append(r[0].copy())
        accels.append(np.abs(c.motion.acceleration(t)[:3]).max())
        eta = r[0].copy()
    a = np.abs(np.diff(np.array(xs)[:, :3], 2, axis=0)).max() / TS ** 2
    assert a < 0.1 * 1.5 + 0.2, a           # the catching up's 0.1 m/s^2, the target's own none
    assert max(accels[8:]) < 0.2, accels


@pytest.mark.parametrize("jitter", [0.004, -0.003])
def test_the_row_before_t_is_the_followed_reference_at_a_jittered_step(naminow, jitter):
    """The scheduled MPC1 takes the reference rows r_{k-1} .. r_{k+N+1}. A bridge steps at the
    vehicle's time plus its delay prediction, never exactly one period after the last step:
    r_{k-1} then comes from the reference's mean velocity over the period, the target's
    acceleration included (left out, it was ~1e-4 m off here and biased the first
    feed-forward move). On a constantly accelerating dock, followed and caught up, it is the
    dock's pose one period before."""
    import copy

    from auv_hil.controllers import make_controller

    c = make_controller("mpc1-robust", naminow, TS)
    acc, v0 = np.array([0.0, 0.0, 0.02, 0, 0, 0]), np.array([0.1, 0.05, 0.0, 0, 0, 0])

    def dock(t):
        return v0 * t + 0.5 * acc * t * t

    start = np.array([-0.3, 0.0, 0.0, 0, 0, 0])
    for k in range(300):                                   # on the dock by the end
        c.target_velocity = v0 + acc * k * TS
        c.reference(k * TS, start, dock(k * TS))
    assert isinstance(c.plan, Follower)
    t = 300 * TS + jitter
    c.target_velocity = v0 + acc * t
    rows = copy.deepcopy(c).reference(t, start, dock(t))
    assert rows.shape == (c.N + 3, 6)
    assert np.abs(rows[1] - dock(t)).max() < 1e-9
    assert np.abs(rows[0] - dock(t - TS)).max() < 1e-9
