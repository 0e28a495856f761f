"""Analytic closed forms for the plant: terminal velocities and the RK4 error order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_hil.errors import NumericalError
from auv_hil.model.current import Current
from auv_hil.sim.plant import INS, Plant


def test_rises_at_terminal_heave_speed(naminow):
    p = Plant(naminow, Current(), 0.01, np.zeros(6), np.zeros(6))
    p.step(np.zeros(6), 1000)  # 10 s: heave time constant is about 1.2 s
    expected = -math.sqrt((1999.0 - 1940.0) / 574.0)
    assert expected == pytest.approx(-0.3206, abs=1e-4)
    assert p.nu[2] == pytest.approx(expected, rel=0.01)


def test_surge_terminal_speed(naminow):
    p = Plant(naminow, Current(), 0.01, np.zeros(6), np.zeros(6))
    p.step(np.array([100.0, 0, 59.0, 0, 0, 0]), 4000)
    assert p.nu[0] == pytest.approx(math.sqrt(100 / 12.7), rel=0.01)
    assert abs(p.nu[2]) < 1e-6


def test_rk4_error_falls_16x_when_step_halved(naminow):
    tau = np.array([100.0, 30.0, 89.0, 1.0, 3.0, 8.0])
    nu0 = np.array([0.5, 0.1, 0.05, 0.01, 0.01, 0.02])
    cur = Current("paper", 0.2, 0.47, 0.2)

    def run(dt):
        p = Plant(naminow, cur, dt, np.zeros(6), nu0)
        p.step(tau, int(round(10 / dt)))
        return p.x

    ref = run(0.005)
    e1 = np.linalg.norm(run(0.05) - ref)
    e2 = np.linalg.norm(run(0.025) - ref)
    assert 10.0 <= e1 / e2 <= 20.0


def test_non_finite_wrench_is_refused(naminow):
    p = Plant(naminow, Current(), 0.01, np.zeros(6), np.zeros(6))
    with pytest.raises(NumericalError, match="finite"):
        p.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert p.steps == 0 and np.all(p.x == 0)


def test_paper_current_body_frame():
    c = Current("paper", 0.2, 3 * math.pi / 20, 0.2, offset_on_heave=True)
    assert np.allclose(c.nu_c(0.0), [0.4, 0.4, 0.2, 0, 0, 0])
    code = Current("paper", 0.2, 3 * math.pi / 20, 0.2, offset_on_heave=False)
    assert np.allclose(code.nu_c(0.0), [0.4, 0.4, 0.0, 0, 0, 0])


def test_ins_noise_seeded_and_sized():
    a = INS(np.full(12, 1e-4), seed=7).measure(np.zeros(12))
    b = INS(np.full(12, 1e-4), seed=7).measure(np.zeros(12))
    assert np.array_equal(a, b)
    z = INS(np.full(12, 1e-4), seed=7)
    samples = np.array([z.measure(np.zeros(12)) for _ in range(4000)])
    assert samples.std() == pytest.approx(1e-4, rel=0.05)
    assert np.array_equal(INS(np.full(12, 1e-4), 1, enabled=False).measure(np.ones(12)),
                          np.ones(12))


def test_compiled_plant_matches_reference(remus, naminow):
    cur = Current("paper", 0.2, 0.47, 0.2)
    tau = np.array([10.0, 3.0, 8.9, 0.1, 0.3, 0.8])
    nu0 = np.array([0.5, 0.1, 0.05, 0.01, 0.01, 0.02])
    tumble = (np.array([0, 0, 0, 0.3, 1.4, -2.9]), np.array([0.2, 0, 0.1, 2.0, 1.5, -1.0]))
    for m in (remus, naminow):
        for eta0, nu in ((np.zeros(6), nu0), tumble):
            a = Plant(m, cur, 0.01, eta0, nu)
            b = Plant(m, cur, 0.01, eta0, nu, kernels="numpy")
            a.step(tau, 500)
            b.step(tau, 500)
            assert np.allclose(a.s, b.s, rtol=1e-12, atol=1e-12)
            assert np.allclose(a.x, b.x, rtol=1e-12, atol=1e-12)


def _pitch_past_vertical(plant: Plant, M: float, seconds: float):
    """Hold a pure pitch moment M (N m); per physics step: the Euler outputs, q, pitch rate."""
    rows = []
    for _ in range(int(round(seconds / plant.dt))):
        plant.step(np.array([0, 0, 0, 0, M, 0.0]))
        rows.append((plant.x.copy(), plant.q, plant.R))
    return rows


def test_hull_pitched_through_the_vertical_is_integrated(naminow):
    """From rest, a pure pitch moment turns the hull nose-up through theta = pi/2 and on: no
    error; the motion stays in the x-z plane (CG = CB, the wrench has no lateral part), so the
    rotation is R_y(theta_c) with theta_c the integral of the pitch rate q."""
    p = Plant(naminow, Current(), 0.01, np.zeros(6), np.zeros(6))
    rows = _pitch_past_vertical(p, 400.0, 8.0)
    xs = np.array([r[0] for r in rows])
    assert np.all(np.isfinite(xs))
    assert np.abs(xs[:, [7, 9, 11]]).max() < 1e-9            # v, p, r stay zero
    R = np.array([r[2] for r in rows])
    theta_c = np.unwrap(np.arctan2(-R[:, 2, 0], R[:, 0, 0]))  # continuous pitch of R_y
    assert theta_c.max() > math.pi / 2 + 0.5, theta_c.max()  # well past the vertical
    qrate = np.concatenate(([0.0], xs[:, 10]))
    integral = np.cumsum(0.5 * (qrate[1:] + qrate[:-1]) * p.dt)
    assert np.abs(theta_c - integral).max() < 1e-3
    # past the vertical the Euler outputs are (pi, pi - theta_c, pi): the INS's own convention
    past = theta_c > math.pi / 2 + 0.1
    assert np.allclose(np.abs(xs[past, 3]), math.pi) and np.allclose(np.abs(xs[past, 5]),
                                                                      math.pi)
    assert np.allclose(xs[past, 4], math.pi - theta_c[past], atol=1e-9)


def test_quaternion_stays_unit_over_60_s_of_tumbling(naminow):
    cur = Current("paper", 0.3, math.pi / 10, 0.1)
    p = Plant(naminow, cur, 0.01, np.zeros(6), np.zeros(6))
    tau = np.array([20.0, -40.0, 30.0, 15.0, 300.0, -200.0])
    worst, turns = 0.0, []
    for _ in range(6000):
        p.step(tau)
        worst = max(worst, abs(np.linalg.norm(p.s[3:7]) - 1.0))
        turns.append(p.R[2, 2])
    assert worst < 1e-9
    assert min(turns) < -0.9  # it really tumbled: upside down at some instant


def test_euler_outputs_agree_with_an_independent_euler_angle_integration(naminow):
    """Away from the singularity the quaternion plant gives the Euler-angle equations' states:
    the wrenches of MPC1's closed-loop paper run (max-current, first 10 s) replayed through
    paper eqs. (1)-(2) on the Euler-angle state (``dynamics.state_derivative``), integrated by
    scipy's DOP853 at rtol 1e-10 (another method, another state), agree to 1e-6."""
    from scipy.integrate import solve_ivp

    from auv_hil.controllers import make_controller
    from auv_hil.model.dynamics import state_derivative
    from auv_hil.model.scenario import load_scenario
    from auv_hil.offline.closed_loop import run_closed_loop

    sc = load_scenario("max-current")
    log = run_closed_loop(sc, naminow, make_controller("mpc1", naminow, sc.Ts))
    x = np.concatenate((sc.eta0, sc.nu0))
    worst = 0.0
    for k, tau in enumerate(log.tau[:100]):
        sol = solve_ivp(lambda t, y, tau=tau: state_derivative(naminow, y, tau, sc.current.nu_c(t)),
                        (k * sc.Ts, (k + 1) * sc.Ts), x, method="DOP853", rtol=1e-10,
                        atol=1e-12)
        x = sol.y[:, -1]
        worst = max(worst, np.abs(x - log.x[k + 1]).max())
    assert np.abs(log.x[:, 4]).max() < 0.5  # away from the singularity, as said
    assert worst < 1e-6, worst


def test_non_finite_state_still_raises(naminow):
    p = Plant(naminow, Current(), 0.01, np.zeros(6), np.zeros(6))
    with pytest.raises(NumericalError, match="non-finite"):
        p.step(np.array([1e300, 0, 0, 0, 0, 0]), 10)
    assert np.all(np.isfinite(p.x)) and np.all(np.isfinite(p.s))
