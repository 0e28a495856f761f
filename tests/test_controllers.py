"""MPC building blocks: eq. (19) prediction, first-order accuracy, QP backends, fallback; the
Controller API: the applied wrench as tau_{k-1}, injected QP failures, which errors a step
absorbs."""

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
from auv_hil.sim.plant import Plant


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
    tau = ctrl.step(0.0, np.zeros(6), np.zeros(6), np.array([0.5, 0.5, 0, 0, 0, -0.1]),
                    tau_applied=tau_prev)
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
def test_numerical_failure_holds_previous_wrench(naminow, name):
    """A state at the pitch singularity cannot be linearised: the step holds tau_{k-1},
    flags the fallback and counts it, and the service keeps running."""
    ctrl = make_controller(name, naminow, 0.1)
    eta = np.array([0, 0, 0, 0, np.pi / 2 - 0.001, 0])
    tau = ctrl.step(0.0, eta, np.zeros(6), np.zeros(6), tau_applied=[1.0, 2, 3, 4, 5, 6])
    assert np.array_equal(tau, [1.0, 2, 3, 4, 5, 6])
    assert ctrl.info.fallback and ctrl.qp_failures == 1
    assert "numerical failure" in ctrl.info.status


REF = np.array([0.5, 0.5, 0, 0, 0, -0.1])


def test_tau_prev_is_the_last_output_and_read_only(naminow):
    ctrl = make_controller("mpc1", naminow, 0.1)
    tau = ctrl.step(0.0, np.zeros(6), np.zeros(6), REF)
    assert np.array_equal(ctrl.tau_prev, tau) and np.any(tau != 0)
    with pytest.raises(AttributeError):
        ctrl.tau_prev = np.zeros(6)
    ctrl.tau_prev[:] = 1e6                    # a copy: the controller's state is untouched
    assert np.array_equal(ctrl.tau_prev, tau)


@pytest.mark.parametrize("name", ["mpc1", "mpc1-robust", "mpc2", "mpc3"])
def test_applied_equal_to_last_output_changes_nothing(naminow, name):
    a, b = make_controller(name, naminow, 0.1), make_controller(name, naminow, 0.1)
    rng = np.random.default_rng(4)
    for k in range(6):
        eta, nu = rng.normal(0, 0.1, 6), rng.normal(0, 0.05, 6)
        ta = a.step(0.1 * k, eta, nu, REF, tau_applied=a.tau_prev)
        tb = b.step(0.1 * k, eta, nu, REF)
        assert np.array_equal(ta, tb)


def test_increment_builds_on_the_applied_wrench(naminow):
    """Eq. (23) with tau_{k-1} the applied wrench: without wrench limits MPC1's move does not
    depend on tau_{k-1}, so tau_k - tau_applied is the same whatever was applied."""
    a, b = make_controller("mpc1", naminow, 0.1), make_controller("mpc1", naminow, 0.1)
    eta, nu = np.array([0.1, -0.1, 0.05, 0.01, 0.0, 0.1]), np.array([0.2, 0, 0, 0, 0, 0.01])
    for c in (a, b):
        c.step(0.0, eta, nu, REF)
    ap, bp = np.array([40.0, -30, 59, 1, 2, 3]), np.array([-200.0, 100, 0, -5, 0, 8])
    ta = a.step(0.1, eta + 0.01, nu, REF, tau_applied=ap)
    tb = b.step(0.1, eta + 0.01, nu, REF, tau_applied=bp)
    assert np.allclose(ta - ap, tb - bp, rtol=0, atol=1e-9)
    assert np.array_equal(a.tau_prev, ta)


def test_feeding_back_the_clipped_wrench_prevents_windup(naminow):
    """An autopilot that clips the wrench to +-150 N / +-50 N m: fed the applied (clipped) wrench,
    MPC1 docks under the max current; building on its own unclipped output instead, its
    wrench winds up far beyond the limit and the vehicle never settles."""
    sc = load_scenario("max-current").with_(duration_s=20.0, ins_noise=False)
    lim = np.array([150.0, 150, 150, 50, 50, 50])
    final, peak = {}, {}
    for feedback in (True, False):
        ctrl = make_controller("mpc1", naminow, sc.Ts)
        p = Plant(naminow, sc.current, sc.dt, sc.eta0, sc.nu0)
        applied, cmds, errs = np.zeros(6), [], []
        for k in range(sc.n_control):
            t = k * sc.Ts
            tau = ctrl.step(t, p.eta, p.nu, sc.eta_ref(t),
                            tau_applied=applied if feedback else None)
            applied = np.clip(tau, -lim, lim)
            p.step(applied, sc.substeps)
            cmds.append(tau)
            errs.append(p.eta - sc.eta_ref(t + sc.Ts))
        final[feedback] = np.abs(np.array(errs[-20:])).mean(axis=0)
        peak[feedback] = np.abs(np.array(cmds)).max()
    assert final[True][:3].max() < 5e-3 and final[True][3:].max() < 5e-3
    assert final[False][:3].max() > 0.1 and peak[False] > 10 * lim.max()


def test_non_finite_applied_wrench_rejected(naminow):
    ctrl = make_controller("mpc1", naminow, 0.1)
    with pytest.raises(ValueError, match="tau_applied"):
        ctrl.step(0.0, np.zeros(6), np.zeros(6), REF, tau_applied=[np.inf, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="tau_applied"):
        ctrl.step(0.0, np.zeros(6), np.zeros(6), REF, tau_applied=np.zeros(3))


@pytest.mark.parametrize("name", ["mpc1", "mpc1-robust", "mpc2", "mpc3"])
def test_injected_qp_failure_takes_the_fallback(naminow, name):
    ctrl = make_controller(name, naminow, 0.1)
    failing = {"on": False}
    ctrl.inject_qp_failure(lambda: failing["on"])
    rng = np.random.default_rng(2)
    states = [(rng.normal(0, 0.05, 6), rng.normal(0, 0.02, 6)) for _ in range(8)]
    tau0 = ctrl.step(0.0, *states[0], REF)
    assert not ctrl.info.fallback and ctrl.qp_failures == 0
    failing["on"] = True
    nu_cmd = getattr(ctrl, "nu_cmd", None)
    held = np.array([10.0, -20, 30, 1, 2, 3])
    for k in range(1, 4):
        tau = ctrl.step(0.1 * k, *states[k], REF, tau_applied=held if k == 3 else None)
        assert ctrl.info.fallback and ctrl.info.status == "injected failure"
        if nu_cmd is None:        # MPC1, MPC2: tau_k = tau_{k-1}
            assert np.array_equal(tau, held if k == 3 else tau0)
        else:                     # MPC3: the commanded velocity is held (dnu = 0)
            assert np.array_equal(ctrl.nu_cmd, nu_cmd)
    assert ctrl.qp_failures == 3
    failing["on"] = False
    ctrl.step(0.4, *states[4], REF)
    assert not ctrl.info.fallback and ctrl.info.status == "solved" and ctrl.qp_failures == 3
    failing["on"] = True
    ctrl.inject_qp_failure(None)     # removed: the QP is solved again
    ctrl.step(0.5, *states[5], REF)
    assert not ctrl.info.fallback and ctrl.qp_failures == 3


def test_injecting_qp_failure_needs_a_qp(naminow):
    from auv_hil.controllers.base import Controller
    from auv_hil.errors import ConfigError

    class Hold(Controller):
        def _reset(self) -> None:
            pass

        def _step(self, t, eta, nu, eta_ref):
            return np.zeros(6)

    with pytest.raises(ConfigError, match="QP"):
        Hold(naminow, 0.1).inject_qp_failure(lambda: True)


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "mpc3"])
def test_config_error_in_a_step_propagates(naminow, name, monkeypatch):
    """Only numerical errors are absorbed as a held wrench; a ConfigError (a ValueError) or any
    other bug raised inside a step reaches the caller and is not counted."""
    from auv_hil.errors import ConfigError

    ctrl = make_controller(name, naminow, 0.1)

    def bad(*_a):
        raise ConfigError("solver misconfigured")

    monkeypatch.setattr(ctrl.qp, "solve", bad)
    with pytest.raises(ConfigError, match="misconfigured"):
        ctrl.step(0.0, np.zeros(6), np.zeros(6), REF)
    monkeypatch.setattr(ctrl.qp, "solve", lambda *_a: 1 / 0)
    ctrl.step(0.1, np.zeros(6), np.zeros(6), REF, tau_applied=np.ones(6))  # ArithmeticError
    assert ctrl.info.fallback and ctrl.qp_failures == 1
    assert np.array_equal(ctrl.tau_prev, np.ones(6))


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_dare_without_stabilising_solution_is_a_numerical_failure(naminow, monkeypatch, kernels):
    """scipy's solve_discrete_are raises LinAlgError when there is no stabilising solution: the
    step holds tau_{k-1} and counts it."""
    from scipy.linalg import solve_discrete_are

    import auv_hil.controllers.mpc1 as mpc1

    def unstabilisable(A, B, Q, R):
        return solve_discrete_are(2 * np.eye(2), np.zeros((2, 1)), np.eye(2), np.eye(1))

    monkeypatch.setattr(mpc1, "dare", unstabilisable)
    ctrl = MPC1(naminow, 0.1, kernels=kernels)
    tau = ctrl.step(0.0, np.zeros(6), np.zeros(6), REF, tau_applied=np.full(6, 2.0))
    assert np.array_equal(tau, np.full(6, 2.0))
    assert ctrl.info.fallback and ctrl.qp_failures == 1
    assert "numerical failure" in ctrl.info.status


def test_dare_of_non_finite_matrices_is_a_numerical_error():
    from auv_hil.controllers.riccati import dare
    from auv_hil.errors import NumericalError

    with pytest.raises(NumericalError, match="non-finite"):
        dare(np.array([[np.inf]]), np.ones((1, 1)), np.eye(1), np.eye(1))


def test_make_controller_refuses_unknown_names_and_fields(naminow):
    from auv_hil.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown controller"):
        make_controller("mpc9", naminow, 0.1)
    with pytest.raises(ConfigError, match="Qx"):
        make_controller("mpc1", naminow, 0.1, Qx=1.0)
    with pytest.raises(ConfigError, match="Nu"):
        make_controller("mpc1", naminow, 0.1, N=2, Nu=3)
    assert make_controller("mpc2", naminow, 0.1, kernels="numpy").kernels == "numpy"
    with pytest.raises(ConfigError, match="output_increment"):
        make_controller("mpc1", naminow, 0.1, output_increment="constant")
    with pytest.raises(ConfigError, match="dy_from"):
        make_controller("mpc1", naminow, 0.1, dy_from="gps")


def test_paper_presets_have_no_approach_and_the_others_wrap_the_same_algorithm(naminow):
    from auv_hil.controllers import MPC1, MPC2, MPC3, ApproachController

    for name, algo in (("mpc1", MPC1), ("mpc2", MPC2), ("mpc3", MPC3)):
        c = make_controller(name, naminow, 0.1)
        assert type(c) is algo and c.tuning.approach is None
        assert c.tuning.output_increment == "held" and c.tuning.dy_from == "position"
    for name, algo in (("mpc1-robust", MPC1), ("mpc2-approach", MPC2), ("mpc3-approach", MPC3)):
        c = make_controller(name, naminow, 0.1)
        assert isinstance(c, ApproachController) and type(c.inner) is algo
        assert c.name == name and c.tuning is c.inner.tuning
    # the approach can be switched off by a tuning override: the bare algorithm
    assert type(make_controller("mpc1-robust", naminow, 0.1, approach=None)) is MPC1
