"""The delay predictor integrates the nominal model; it converges to a finer integration, and
the compiled and numpy kernels agree."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.model.current import Current
from auv_hil.sim.plant import Plant
from auv_hil.sim.predictor import Predictor


def test_predictor_converges_to_a_finer_integration_without_current(naminow):
    """Independent of the predictor's own step: a plant integrated 20x finer (dt = 0.5 ms)
    is the reference. RK4's global error is O(h^4): at the predictor's 10 ms step over 50 ms
    it is below 1e-7 here, and both kernels agree with each other to 1e-9."""
    eta = np.array([0.1, -0.2, 0.05, 0.01, 0.02, -0.1])
    nu = np.array([0.3, 0.1, -0.05, 0.01, -0.02, 0.03])
    tau = np.array([50.0, -20.0, 70.0, 1.0, -2.0, 5.0])
    fine = Plant(naminow, Current(), 0.0005, eta, nu)
    fine.step(tau, 100)
    out = {}
    for kernels in ("compiled", "numpy"):
        e, n = Predictor(naminow, kernels=kernels)(eta, nu, tau, 0.05)
        out[kernels] = np.concatenate((e, n))
        assert np.allclose(out[kernels], fine.x, rtol=0, atol=1e-7)
        assert not np.allclose(out[kernels], np.concatenate((eta, nu)), atol=1e-4)  # it moved
    assert np.allclose(out["compiled"], out["numpy"], rtol=0, atol=1e-9)
    e0, n0 = Predictor(naminow)(eta, nu, tau, 0.0)
    assert e0 is eta and n0 is nu


def test_the_predictor_learns_the_current_it_cannot_see(naminow):
    """A hull sliding 0.27 m/s in sway across a 0.05 m/s current, the wrench holding it there
    (the plant, with the current, stays within 0.1 mm/s over the run). The nominal model, with
    no current, predicts over 10 ms a velocity change that is not there (0.4 mm/s in sway).
    After 40 measured states 0.1 s apart (each weighted 0.1: 1.5 % left to learn) the
    prediction is true to a twentieth of that, and the learnt error is the model's; a gap
    starts a new interval and learns nothing."""
    current = Current("constant", velocity=(0.0, 0.05, 0.0))
    eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    nu = np.array([0.0, -0.27, 0.0, 0.0, 0.0, 0.0])
    # the wrench that holds the sway speed: the plant's own acceleration balanced by the mass
    tau = np.zeros(6)
    for _ in range(30):
        p = Plant(naminow, current, 0.001, eta, nu)
        p.step(tau, 10)
        tau = tau - naminow.M @ ((p.x[6:] - nu) / 0.01)
    plant = Plant(naminow, current, 0.001, eta, nu)
    pred = Predictor(naminow)
    naive = Predictor(naminow)
    states = []
    for k in range(41):
        states.append(plant.x.copy())
        pred.learn(0.1 * k, plant.x[:6], plant.x[6:], tau)
        plant.step(tau, 100)
    x = states[-1]
    truth = Plant(naminow, current, 0.001, x[:6], x[6:])
    truth.step(tau, 10)
    _, n_naive = naive(x[:6], x[6:], tau, 0.01)
    _, n_learnt = pred(x[:6], x[6:], tau, 0.01)
    err_naive = np.abs(n_naive - truth.x[6:]).max()
    err_learnt = np.abs(n_learnt - truth.x[6:]).max()
    assert abs(plant.x[7] - nu[1]) < 1e-4 and err_naive > 1e-4
    assert err_learnt < err_naive / 20, (err_learnt, err_naive)
    assert pred.model_error[1] == pytest.approx(-(n_naive[1] - truth.x[7]) / 0.01, rel=0.1)
    before = pred.model_error.copy()
    pred.learn(5.0, x[:6], x[6:], tau)          # 3 s later: no interval to learn from
    assert np.array_equal(pred.model_error, before)
