"""kernels="numpy" is the numpy reference of every controller; the compiled path gives
the same wrench.

Tolerance: |tau_fast - tau_ref| <= 1e-9 * max |tau_ref| over the sequence, i.e. relative to the
wrench scale of the run (hundreds of N here, so about 1e-7 N absolute); 1e-8 for mpc1-robust
(``RTOL_BY_NAME``).
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.model.scenario import load_scenario
from auv_hil.offline.closed_loop import run_closed_loop
from auv_hil.sim.plant import INS, Plant

NAMES = ["mpc1", "mpc1-robust", "mpc2", "mpc3"]
RTOL = 1e-9
# mpc1-robust's terminal weight is the DARE of the horizon's last scheduled pair
# (controllers.scheduled), which moves with the preview from step to step: the compiled path's
# Newton iteration from the last step's P ends within ~3e-9 of scipy's there (measured), and
# the wrench follows it
RTOL_BY_NAME = {"mpc1-robust": 1e-8}


def _pair(name, model, Ts):
    return (make_controller(name, model, Ts, kernels="compiled"),
            make_controller(name, model, Ts, kernels="numpy"))


@pytest.fixture
def no_compiled_model(monkeypatch):
    """Make every compiled model/controller kernel raise: the reference must not touch them."""
    import numba

    from auv_hil.controllers import compiled as cc
    from auv_hil.model import compiled as mc

    def refuse(*_a, **_k):
        raise AssertionError("the reference path called a compiled kernel")

    for mod in (cc, mc):
        for n, f in list(vars(mod).items()):
            if isinstance(f, numba.core.registry.CPUDispatcher):
                monkeypatch.setattr(mod, n, refuse)
    monkeypatch.setattr(mc, "pack_model", refuse)


@pytest.mark.parametrize("name", NAMES)
def test_reference_uses_no_compiled_kernel(naminow, name, no_compiled_model):
    ref = make_controller(name, naminow, 0.1, kernels="numpy")
    assert ref.kernels == "numpy"
    rng = np.random.default_rng(1)
    for k in range(3):
        tau = ref.step(0.1 * k, rng.normal(0, 0.1, 6), rng.normal(0, 0.05, 6), np.full(6, 0.1))
        assert np.all(np.isfinite(tau)) and not ref.info.fallback


@pytest.mark.parametrize("name", NAMES)
def test_fast_equals_reference_along_the_docking_run(naminow, name):
    """Both controllers see the same measurements of one closed loop (the fast one drives the
    plant under the max-current scenario, INS noise on) and the same applied wrench."""
    sc = load_scenario("max-current").with_(duration_s=15.0)
    fast, ref = _pair(name, naminow, sc.Ts)
    plant = Plant(naminow, sc.current, sc.dt, sc.eta0, sc.nu0)
    ins = INS(sc.ins_sigma, sc.seed, sc.ins_noise)
    applied = np.zeros(6)
    taus_f, taus_r = [], []
    for k in range(sc.n_control):
        t = k * sc.Ts
        meas = ins.measure(plant.x)
        a = fast.step(t, meas[:6], meas[6:], sc.eta_ref(t), tau_applied=applied)
        b = ref.step(t, meas[:6], meas[6:], sc.eta_ref(t), tau_applied=applied)
        taus_f.append(a)
        taus_r.append(b)
        plant.step(a, sc.substeps)
        applied = a
    tf, tr = np.array(taus_f), np.array(taus_r)
    assert len(tr) >= 50 and fast.qp_failures == ref.qp_failures == 0
    assert np.abs(tr).max() > 100.0                      # the run did move the vehicle
    assert np.abs(tf - tr).max() <= RTOL * np.abs(tr).max()


@pytest.mark.parametrize("name", NAMES)
def test_fast_equals_reference_on_varied_states(naminow, name):
    """60 steps on random poses (roll, pitch up to about 0.4 rad, any heading), velocities and
    applied wrenches, against a moving reference."""
    fast, ref = _pair(name, naminow, 0.1)
    rng = np.random.default_rng(7)
    tf, tr = [], []
    for k in range(60):
        eta = rng.normal(0, [1.0, 1.0, 0.5, 0.2, 0.2, 1.5])
        nu = rng.normal(0, [0.3, 0.2, 0.1, 0.05, 0.05, 0.1])
        eta_ref = rng.normal(0, [1.0, 1.0, 0.5, 0.0, 0.0, 0.5])
        applied = rng.normal(0, [200, 200, 200, 5, 20, 20])
        tf.append(fast.step(0.1 * k, eta, nu, eta_ref, tau_applied=applied))
        tr.append(ref.step(0.1 * k, eta, nu, eta_ref, tau_applied=applied))
    tf, tr = np.array(tf), np.array(tr)
    assert fast.qp_failures == ref.qp_failures
    assert np.abs(tf - tr).max() <= RTOL_BY_NAME.get(name, RTOL) * np.abs(tr).max()


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "mpc3"])
def test_independent_closed_loops_agree(naminow, name):
    """Two whole max-current runs, each controller in its own loop (its own wrench fed back,
    float32 on the wire): the trajectories of the wrench agree to 1e-6 relative (a float32
    rounding that flips is the largest difference)."""
    sc = load_scenario("max-current")
    fast, ref = _pair(name, naminow, sc.Ts)
    lf, lr = run_closed_loop(sc, naminow, fast), run_closed_loop(sc, naminow, ref)
    assert np.abs(lf.tau - lr.tau).max() <= 1e-6 * np.abs(lr.tau).max()
