"""The approach planner in front of the MPC, and mpc1-robust docking where the paper's MPC1 rolls
over: the plan's limits and end points, re-planning from the measured pose, the preview handed to
the MPC, the integrated output increment against the frozen LPV model."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from auv_hil.controllers import ApproachController, make_controller
from auv_hil.controllers.approach import ApproachPlan, short_way
from auv_hil.controllers.base import reference_horizon
from auv_hil.controllers.mpc1 import velocity_form_prediction
from auv_hil.controllers.tuning import ApproachSettings
from auv_hil.model.current import Current
from auv_hil.model.scenario import load_scenario
from auv_hil.offline.closed_loop import run_closed_loop

SPEED = np.array([0.4, 0.4, 0.4, 0.2, 0.2, 0.2])
ACCEL = np.array([0.1, 0.1, 0.1, 0.05, 0.05, 0.05])


@pytest.mark.parametrize("goal", [[3.0, -3.0, 1.0, 0.0, 0.0, math.pi / 2],
                                  [0.05, 0.0, 0.0, 0.0, 0.0, 0.0],        # a triangle profile
                                  [-1.0, 2.5, -0.7, 0.1, -0.1, -1.2]])
def test_plan_keeps_its_limits_and_ends_at_the_goal(goal):
    start = np.array([0.2, 0.1, -0.3, 0.0, 0.02, 0.1])
    plan = ApproachPlan(4.0, start, np.array(goal), SPEED, ACCEL)
    dt = 1e-3
    t = np.arange(0.0, 4.0 + plan.duration + 2.0, dt)
    p = plan(t)
    assert np.allclose(p[t <= 4.0], start) and np.allclose(p[-1], goal)
    assert np.allclose(plan(4.0 + plan.duration), goal, atol=1e-12) and plan.done(t[-1])
    v = np.diff(p, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    assert np.all(np.abs(v) <= SPEED * (1 + 1e-6))
    assert np.all(np.abs(a[1:-1]) <= ACCEL * (1 + 1e-3) + 1e-9)   # the kinks aside
    # in each group (position, attitude) the slowest axis sets the pace: it reaches its speed
    # or its acceleration limit
    at_limit = (np.isclose(np.abs(v).max(axis=0), SPEED, rtol=1e-3)
                | np.isclose(np.abs(a[1:-1]).max(axis=0), ACCEL, rtol=1e-2))
    delta = np.array(goal) - start
    for g in (slice(0, 3), slice(3, 6)):
        assert np.any(at_limit[g]) or not np.any(delta[g])
    # a straight line in space and one in angle space: start + s_group (goal - start), each
    # group's s monotonic and shared by its axes
    s = plan.s(t)
    assert np.allclose(p, start + s * delta)
    assert np.all(np.diff(s, axis=0) >= -1e-15)
    assert np.all(s[:, :3] == s[:, :1]) and np.all(s[:, 3:] == s[:, 3:4])


def test_the_position_does_not_wait_for_the_heading():
    # a 3 rad turn at 0.2 rad/s takes 19 s, a 2 m move at 0.4 m/s 9 s: the move is done first
    start = np.zeros(6)
    goal = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    plan = ApproachPlan(0.0, start, goal, SPEED, ACCEL)
    move = ApproachPlan(0.0, start, np.array([2.0, 0, 0, 0, 0, 0]), SPEED, ACCEL)
    turn = ApproachPlan(0.0, start, np.array([0, 0, 0, 0, 0, 3.0]), SPEED, ACCEL)
    assert move.duration == pytest.approx(9.0) and turn.duration == pytest.approx(19.0)
    assert plan.duration == turn.duration
    t = np.array([4.0, 9.0, 12.0, 19.0])
    assert np.allclose(plan(t)[:, :3], move(t)[:, :3])
    assert np.allclose(plan(t)[:, 3:], turn(t)[:, 3:])
    assert plan(9.0)[0] == pytest.approx(2.0) and plan(9.0)[5] < 1.5
    assert np.allclose(plan.velocity(12.0), [0, 0, 0, 0, 0, 0.2])


def test_angles_are_planned_the_short_way():
    start = np.array([0, 0, 0, 0.1, 0.0, 3.0])
    g = short_way(np.array([0, 0, 0, 0.1 + 2 * math.pi, 0.0, -3.0]), start)
    assert g[3] == pytest.approx(0.1) and g[5] == pytest.approx(-3.0 + 2 * math.pi)
    assert abs(ApproachPlan(0.0, start, np.array([0, 0, 0, 0, 0, -3.0]), SPEED,
                            ACCEL).delta[5]) < 0.3


def test_a_zero_move_is_done_at_once():
    start = np.ones(6) * 0.1
    plan = ApproachPlan(1.0, start, start, SPEED, ACCEL)
    assert plan.duration == 0.0 and np.allclose(plan([0.0, 1.0, 5.0]), start)


class Recorder:
    """A stand-in inner controller that records the reference it is given."""

    name, qp, model, Ts = "rec", None, None, 0.1

    class tuning:  # noqa: N801 -- the attribute the wrapper reads
        N = 20

    def __init__(self):
        from auv_hil.controllers.base import StepInfo
        self.refs, self.resets, self.info = [], 0, StepInfo()

    def step(self, t, eta, nu, ref, tau_applied=None):
        self.refs.append(np.array(ref))
        return np.zeros(6)

    def reset(self):
        self.resets += 1


def test_plans_from_the_measured_pose_at_rest_and_continues_a_moving_plan():
    """From rest (a fresh controller, a finished plan, a reset) a new target is planned from the
    measured pose; a target that arrives while the plan moves continues from the planned pose
    and velocity (no restart from rest, no jump in the reference)."""
    inner = Recorder()
    ctrl = ApproachController(inner, ApproachSettings())
    here, target = np.array([1.0, 2.0, 0.5, 0, 0, 0.3]), np.array([2.0, 2.0, 0.5, 0, 0, 0.3])
    ctrl.step(0.0, here, np.zeros(6), target)
    ref = inner.refs[-1]
    assert ref.shape == (20, 6)                       # the preview over the horizon
    assert np.allclose(ref[0], here, atol=1e-3)       # starts where the vehicle is
    assert np.all(np.diff(ref[:, 0]) > 0) and np.allclose(ref[:, 1:], here[1:])
    for k in range(1, 50):                            # same target: the same plan goes on
        ctrl.step(0.1 * k, here, np.zeros(6), target)
    assert ctrl.replans == 1
    assert inner.refs[-1][0, 0] > ref[-1, 0]
    planned = ctrl.plan(5.0)
    speed = ctrl.plan.velocity(5.0)
    moved = np.array([1.5, 2.5, 0.5, 0, 0, 0.3])      # measured far from the plan
    ctrl.step(5.0, moved, np.zeros(6), here)          # a new target while moving (x 0.9 m/s^..)
    first = inner.refs[-1][0]
    assert ctrl.replans == 2 and speed[0] > 0.05
    # from the planned pose, still moving on at (about) the planned speed: no jump back to rest
    assert abs(first[0] - (planned[0] + speed[0] * 0.1)) < 0.1 * 0.1 * 0.1 + 1e-9
    assert np.allclose(first[1:], planned[1:], atol=1e-9)
    for k in range(51, 400):                          # it comes back to `here` and stops there
        ctrl.step(0.1 * k, here, np.zeros(6), here)
    assert np.allclose(inner.refs[-1], here, atol=1e-6)
    ctrl.step(40.0, moved, np.zeros(6), target)       # at rest: planned from the measured pose
    assert ctrl.replans == 3 and np.allclose(inner.refs[-1][0], moved, atol=1e-3)
    ctrl.reset()                                      # a reset: planned again, from here
    ctrl.step(41.0, target, np.zeros(6), here)
    assert inner.resets == 1 and ctrl.replans == 4
    assert np.allclose(inner.refs[-1][0], target, atol=1e-3)
    with pytest.raises(ValueError):
        ctrl.step(42.0, here, np.zeros(6), np.full(6, np.nan))


def test_without_preview_the_plan_at_t_is_held():
    inner = Recorder()
    ctrl = ApproachController(inner, ApproachSettings(preview=False))
    ctrl.step(0.0, np.zeros(6), np.zeros(6), np.array([1.0, 0, 0, 0, 0, 0]))
    assert inner.refs[-1].shape == (6,) and np.allclose(inner.refs[-1], 0.0)


def test_reference_horizon_holds_a_target_and_checks_a_preview():
    assert np.array_equal(reference_horizon(np.arange(6.0), 3), np.tile(np.arange(6.0), (3, 1)))
    with pytest.raises(ValueError):
        reference_horizon(np.zeros((4, 6)), 3)


@pytest.mark.parametrize("seed", range(3))
def test_integrated_increment_is_the_frozen_lpv_model_and_held_is_not(seed):
    """nu_{k+1} = A nu_k + B tau_k, y_{k+1} = y_k + H nu_k with A, H frozen: the integrated
    prediction reproduces it exactly from (dnu_k, dy_k = H nu_{k-1}, y_k); eq. 19 does not."""
    rng = np.random.default_rng(seed)
    N, Nu = 20, 2
    A = np.eye(6) + 0.05 * rng.standard_normal((6, 6))
    B = 0.01 * rng.standard_normal((6, 6))
    H = 0.1 * rng.standard_normal((6, 6))
    nu_prev, nu, y = rng.standard_normal(6), rng.standard_normal(6), rng.standard_normal(6)
    tau_prev = rng.standard_normal(6)
    U = rng.standard_normal(6 * Nu)
    # the frozen model's own past: nu_k = A nu_{k-1} + B tau_{k-1} + w, w what makes it so
    w = nu - A @ nu_prev - B @ tau_prev
    v, yy, tau, ys = nu.copy(), y.copy(), tau_prev.copy(), []
    for i in range(N):
        if i < Nu:
            tau = tau + U[6 * i:6 * i + 6]
        yy = yy + H @ v
        v = A @ v + B @ tau + w
        ys.append(yy)
    x0 = np.concatenate((nu - nu_prev, y))
    dy = H @ nu_prev
    want = np.concatenate(ys)
    pr = velocity_form_prediction(A, B, H, N, Nu, integrated=True)
    assert np.allclose(pr.Phi @ x0 + pr.Gamma @ U + pr.Psi @ dy, want, rtol=1e-9, atol=1e-9)
    held = velocity_form_prediction(A, B, H, N, Nu)
    assert not np.allclose(held.Phi @ x0 + held.Gamma @ U + held.Psi @ dy, want, atol=1e-3)


def _run(name, target, current, seed=None):
    sc = load_scenario("max-current-realistic-ins")
    refs = sc.ref_etas.copy()
    refs[-1] = target
    sc = sc.with_(ref_etas=refs, current=current)
    from auv_hil.model.dynamics import Model
    from auv_hil.model.vehicle import load_vehicle
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    return run_closed_loop(sc, model, make_controller(name, model, sc.Ts), seed)


@pytest.mark.parametrize("target", [[1.0, -0.5, 0.3, 0.0, 0.0, 0.3],     # issue 13: mpc1 rolls
                                    [0.0, -0.5, 0.3, 0.0, 0.0, 0.0],     # sway + heave
                                    [-3.0, 3.0, 1.0, 0.0, 0.0, -math.pi / 2]])
def test_mpc1_robust_docks_where_the_paper_mpc1_rolls_over(target):
    cur = Current("paper", 0.3, math.pi / 10, 0.1)
    log = _run("mpc1-robust", target, cur)
    err = log.x[:, :6] - log.ref
    tail = log.t >= log.t[-1] - 5.0
    assert log.qp_failures == 0
    assert np.abs(log.x[:, 3:5]).max() < 0.1                      # never near a roll-over
    assert np.abs(err[tail, :3]).mean(axis=0).max() < 5e-3        # docked within 5 mm ...
    assert np.abs(err[tail, 3:]).mean(axis=0).max() < 5e-3        # ... and 5 mrad
    d = np.asarray(target[:3])
    over = (log.x[:, :3] @ d) / (d @ d)                           # progress along the step
    assert over.max() < 1.05                                      # no overshoot beyond 5 %


RESTART_SCENARIO = """
name = "restart-test"
vehicle = "naminow-d"
duration_s = 24.0        # a bridge slow to start (loaded machine: back at 11.5 s, 2.2 m up) redocks
Ts = 0.1
physics_rate_hz = 100.0
origin_depth = 10.0     # m: deep water, as the paper's scenarios
seed = 5

[[reference]]
t = 0.0
eta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[current]                 # horizontal: in failsafe the buoyant hull rises, nothing pushes it
kind = "constant"
velocity = [0.2, 0.2, 0.0]

[ins]
sigma = [1e-3, 1e-3, 1e-3, 5e-4, 5e-4, 5e-4, 5e-3, 5e-3, 5e-3, 1e-3, 1e-3, 1e-3]
"""


def _vehicle_t(svc) -> float:
    """The plant's vehicle time from its last STATUS= line (sent once a second), -1 before."""
    m = re.search(r"t=([0-9.]+)s", svc.status)
    return float(m.group(1)) if m else -1.0


DOCKED_M = 0.02     # "docked": mean position error over the last second, per axis
RISE_S = 2.0        # s of vehicle time the hull is left to rise before a new bridge starts


@pytest.mark.slow
def test_a_restarted_bridge_redocks_a_risen_hull_without_overshoot(tmp_path, services):
    """Bridge SIGKILL mid-run: the plant fails safe (zero wrench) and the buoyant hull rises
    about 1 m until a new bridge is up. The new controller plans the way back from where the
    hull is: no overshoot past the target depth beyond the docking tolerance, no roll-over,
    docked again. Every wait is on the plant's own clock (its STATUS= line), none on a sleep."""
    import json
    import signal

    from auv_hil.harness.procs import free_port

    sc = tmp_path / "restart.toml"
    sc.write_text(RESTART_SCENARIO)
    url = f"udp://127.0.0.1:{free_port()}"
    ready, stats, rec = tmp_path / "ready", tmp_path / "plant.json", tmp_path / "rec.npz"
    plant = services.spawn("plant", "plant", "--scenario", str(sc), "--clock", "realtime",
                           "--listen", url, "--ready-file", str(ready), "--stats-json",
                           str(stats), "--record", str(rec))
    bridge_args = ("bridge", "--controller", "mpc1-robust", "--connect", url, "--scenario",
                   str(sc), "--clock", "realtime")
    b1 = services.spawn("bridge1", *bridge_args)
    services.wait_ready_file(ready, plant)
    services.wait_until(lambda: _vehicle_t(plant) >= 2.0, "2 s of vehicle time under control")
    b1.signal(signal.SIGKILL)
    b1.wait(timeout=10)
    services.wait_until(lambda: "FAILSAFE" in plant.status, "the plant's failsafe",
                        timeout=10, alive=(plant,))
    t_fs = _vehicle_t(plant)
    # at least 2 s of zero wrench on the plant's clock, then the new bridge's start-up
    services.wait_until(lambda: _vehicle_t(plant) >= t_fs + RISE_S, f"{RISE_S} s in failsafe",
                        timeout=20, alive=(plant,))
    services.spawn("bridge2", *bridge_args)
    assert plant.wait(timeout=60) == 0, plant.describe()
    s = json.loads(stats.read_text())
    assert s["failsafe_events"] == 1 and s["cmds_rejected_invalid"] == 0
    first = s["failsafe_periods"][0]
    # The plant checks the command timeout (0.5 s, measured on its wall clock) once per physics
    # step (dt = 0.01 s): on time, it fails safe within 0.5 s + dt of vehicle time after the
    # last command. A plant late when that command came catches up afterwards, so allow two
    # more steps of lateness.
    assert 0.5 - 0.02 <= first["enter_s"] - first["last_cmd_s"] <= 0.5 + 0.01 + 0.02
    back = first["exit_s"]
    assert back is not None
    r = np.load(rec)
    t, x = r["t"], r["x"]
    after = t >= back
    z0 = x[after][0, 2]
    print(f"new bridge in control at t = {back:.2f} s with the hull at z = {z0:.3f} m; "
          f"after: z max {x[after, 2].max():.3f} m, min {x[after, 2].min():.3f} m")
    # it did rise: free for RISE_S at least, from rest, under its net buoyancy B - W = 59 N
    # against m - Z_wdot = 428 kg and Z_ww = -574 kg/m (terminal 0.32 m/s), the hull rises
    # v_t^2 / a * ln cosh(a t / v_t) = 0.25 m in 2 s
    assert z0 < -0.2, (back, z0)
    # the plan ends at the target depth (z = 0, down) and the MPC tracks it: any excursion past
    # it must stay inside the tolerance the vehicle is called docked with
    assert max(0.0, x[after, 2].max()) <= DOCKED_M, x[after, 2].max()
    assert np.abs(x[:, 3:5]).max() < 0.5              # no roll-over
    tail = t >= t[-1] - 1.0
    assert np.abs(x[tail, :3]).mean(axis=0).max() < DOCKED_M, (back, z0)   # docked again
