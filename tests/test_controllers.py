"""MPC building blocks: eq. (19) prediction, first-order accuracy, QP backends, fallback."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.controllers.mpc1 import MPC1, augmented, velocity_form_prediction
from auv_hil.controllers.mpc2 import kf_model, xi_prediction
from auv_hil.controllers.qp import make_qp
from auv_hil.controllers.tuning import MPC1_PAPER
from auv_hil.model.scenario import load_scenario
from auv_hil.offline.closed_loop import run_closed_loop
from plant_sim.plant import Plant


@pytest.mark.parametrize("seed", range(5))
def test_eq19_matches_rollout_of_eqs_16_17(seed):
    rng = np.random.default_rng(seed)
    N, Nu = 20, 2
    A = np.eye(6) + 0.05 * rng.standard_normal((6, 6))
    B = 0.01 * rng.standard_normal((6, 6))
    H = 0.1 * rng.standard_normal((6, 6))
    x0 = rng.standard_normal(12)
    dy = 0.01 * rng.standard_normal(6)
    U = rng.standard_normal(6 * Nu)
    At, Bt, Dt, Gt = augmented(A, B, H)
    x, ys = x0.copy(), []
    for i in range(N):
        dtau = U[6 * i:6 * i + 6] if i < Nu else np.zeros(6)
        x = At @ x + Bt @ dtau + Dt @ dy          # eq. (16), dy held constant
        ys.append(Gt @ x)                         # eq. (17)
    pr = velocity_form_prediction(A, B, H, N, Nu)
    Y = pr.Phi @ x0 + pr.Gamma @ U + pr.Psi @ dy
    assert np.allclose(Y, np.concatenate(ys), rtol=1e-10, atol=1e-10)
    assert np.allclose(pr.PhiN @ x0 + pr.GammaN @ U, x[:6], rtol=1e-10, atol=1e-10)


def test_mpc2_prediction_matches_rollout_of_eq5(naminow):
    rng = np.random.default_rng(3)
    eta, nu = 0.1 * rng.standard_normal(6), 0.2 * rng.standard_normal(6)
    E, F, dn = kf_model(naminow, eta, nu, 0.1)
    N, Nu = 20, 2
    xi0, tau_prev, du = np.concatenate((eta, nu)), 10 * rng.standard_normal(6), rng.normal(
        0, 1e-3, 12)
    U = 10 * rng.standard_normal(6 * Nu)
    Phi, Theta, G = xi_prediction(E, F, N, Nu)
    Y = Phi @ xi0 + Theta @ (F @ tau_prev + dn + du) + G @ U
    xi, tau, ys = xi0.copy(), tau_prev.copy(), []
    for i in range(N):
        if i < Nu:
            tau = tau + U[6 * i:6 * i + 6]
        xi = E @ xi + F @ tau + dn + du
        ys.append(xi[:6])
    assert np.allclose(Y, np.concatenate(ys), rtol=1e-10, atol=1e-12)


def test_mpc1_prediction_first_order_accurate(naminow):
    """With the model as plant (no current) y_{k+1|k} of eq. (19) matches the plant's next output
    to first order: the error is O(Ts^2), so halving Ts cuts it about 4x."""
    from auv_hil.model.current import Current
    from auv_hil.model.lpv import lpv_matrices

    tau_c = np.array([80.0, 40.0, 59.0, 2.0, 5.0, 10.0])
    dtau = np.array([50.0, -30.0, 20.0, 1.0, -3.0, 5.0])
    err = {}
    for Ts in (0.1, 0.05):
        p = Plant(naminow, Current(), Ts / 10, np.zeros(6), np.array([0.3, 0.1, 0, 0, 0, 0.05]))
        p.step(tau_c, 10 * int(round(1.0 / Ts)))            # 1 s of motion
        eta_prev, nu_prev = p.eta.copy(), p.nu.copy()
        p.step(tau_c, 10)                                   # one control period
        eta, nu = p.eta.copy(), p.nu.copy()
        m = lpv_matrices(naminow, eta, nu, Ts)
        pr = velocity_form_prediction(m.A, m.B, m.H, 20, 2)
        x = np.concatenate((nu - nu_prev, eta))
        U = np.concatenate((dtau, np.zeros(6)))
        y1 = (pr.Phi @ x + pr.Psi @ (eta - eta_prev) + pr.Gamma @ U)[:6]
        p.step(tau_c + dtau, 10)                            # tau_k = tau_{k-1} + dtau_k
        err[Ts] = np.linalg.norm(y1 - p.eta)
        assert err[Ts] < 0.1 * np.linalg.norm(p.eta - eta)  # small against the step itself
    assert err[0.05] < 0.35 * err[0.1]


def _recorded_qps(model, n=80):
    from auv_hil.harness.bench import record_qps
    return record_qps(load_scenario("max-current").with_(duration_s=n * 0.1), model)


def test_osqp_matches_daqp_on_recorded_sequence(naminow):
    seq = _recorded_qps(naminow)
    d, o = make_qp("daqp", 12, 20), make_qp("osqp", 12, 20)
    worst = 0.0
    for H, f, A, lo, hi in seq:
        zd, zo = d.solve(H, f, A, lo, hi), o.solve(H, f, A, lo, hi)
        assert zd.ok and zo.ok
        worst = max(worst, np.linalg.norm(zo.z - zd.z) / max(np.linalg.norm(zd.z), 1e-12))
    assert worst <= 1e-4


def test_active_constraint_solved_by_both(naminow):
    H, f, A, lo, hi = _recorded_qps(naminow, 76)[-1]
    free = np.linalg.solve(H, -f)
    row = int(np.argmax(np.abs(A @ free)))
    hi2 = hi.copy()
    hi2[row] = 0.5 * (A @ free)[row] if (A @ free)[row] > 0 else hi2[row]
    lo2 = lo.copy()
    if (A @ free)[row] <= 0:
        lo2[row] = 0.5 * (A @ free)[row]
    for name in ("daqp", "osqp"):
        r = make_qp(name, 12, 20).solve(H, f, A, lo2, hi2)
        assert r.ok
        assert lo2[row] - 1e-6 <= (A @ r.z)[row] <= hi2[row] + 1e-6


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_infeasible_qp_takes_fallback_and_is_counted(naminow, backend):
    # theta_max < 0 makes |theta| <= theta_max impossible: every QP is infeasible
    ctrl = MPC1(naminow, 0.1, MPC1_PAPER.with_(theta_max=-0.1, qp=backend))
    tau_prev = np.array([1.0, 2, 3, 4, 5, 6])
    ctrl.tau_prev = tau_prev.copy()
    tau = ctrl.step(0.0, np.zeros(6), np.zeros(6), np.array([0.5, 0.5, 0, 0, 0, -0.1]))
    assert ctrl.info.fallback and ctrl.qp_failures == 1
    assert ctrl.info.status != "solved"
    assert np.array_equal(tau, tau_prev)  # documented fallback: hold tau_{k-1}


def test_reset_forgets_history(naminow):
    ctrl = make_controller("mpc2", naminow, 0.1)
    ctrl.step(0.0, np.zeros(6), np.zeros(6), np.ones(6) * 0.1)
    ctrl.step(0.1, np.zeros(6), np.zeros(6), np.ones(6) * 0.1)
    assert np.any(ctrl.tau_prev != 0)
    ctrl.reset()
    assert np.all(ctrl.tau_prev == 0) and not ctrl.started


def test_non_finite_measurement_rejected(naminow):
    ctrl = make_controller("mpc1", naminow, 0.1)
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(0.0, np.array([np.nan, 0, 0, 0, 0, 0]), np.zeros(6), np.zeros(6))


def test_wrench_limits_respected(naminow):
    lim = (100.0, 100.0, 100.0, 30.0, 30.0, 30.0)
    from auv_hil.controllers.tuning import Limits
    ctrl = MPC1(naminow, 0.1, MPC1_PAPER.with_(limits=Limits(tau_max=lim)))
    sc = load_scenario("max-current").with_(duration_s=12.0)
    log = run_closed_loop(sc, naminow, ctrl)
    assert np.all(np.abs(log.tau) <= np.array(lim) + 1e-6)
    assert log.saturated_steps > 0 and log.qp_failures == 0


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "mpc3"])
def test_compiled_path_equals_reference(naminow, name):
    """The compiled QP builders (and the warm-started DARE) give the reference's wrench:
    tau within 1e-6 relative over the whole max-current run."""
    from auv_hil.controllers import ALGORITHMS, PRESETS
    algo, tuning = PRESETS[name]
    sc = load_scenario("max-current")
    fast = run_closed_loop(sc, naminow, ALGORITHMS[algo](naminow, sc.Ts, tuning, fast=True))
    ref = run_closed_loop(sc, naminow, ALGORITHMS[algo](naminow, sc.Ts, tuning, fast=False))
    assert np.abs(fast.tau - ref.tau).max() <= 1e-6 * np.abs(ref.tau).max()


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "mpc3"])
def test_numerical_failure_holds_previous_wrench(naminow, name):
    """A state at the pitch singularity cannot be linearised: the step holds tau_{k-1},
    flags the fallback and counts it, and the service keeps running."""
    ctrl = make_controller(name, naminow, 0.1)
    ctrl.tau_prev = np.array([1.0, 2, 3, 4, 5, 6])
    eta = np.array([0, 0, 0, 0, np.pi / 2 - 0.001, 0])
    tau = ctrl.step(0.0, eta, np.zeros(6), np.zeros(6))
    assert np.array_equal(tau, [1.0, 2, 3, 4, 5, 6])
    assert ctrl.info.fallback and ctrl.qp_failures == 1
    assert "numerical failure" in ctrl.info.status
