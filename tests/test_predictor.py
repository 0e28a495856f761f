"""The delay predictor integrates the nominal model; compiled and reference paths agree."""

from __future__ import annotations

import numpy as np

from auv_hil.model.current import Current
from bridge.predictor import Predictor
from plant_sim.plant import Plant


def test_predictor_matches_plant_without_current(naminow):
    eta = np.array([0.1, -0.2, 0.05, 0.01, 0.02, -0.1])
    nu = np.array([0.3, 0.1, -0.05, 0.01, -0.02, 0.03])
    tau = np.array([50.0, -20.0, 70.0, 1.0, -2.0, 5.0])
    p = Plant(naminow, Current(), 0.01, eta, nu)
    p.step(tau, 5)
    for compiled in (True, False):
        e, n = Predictor(naminow, compiled=compiled)(eta, nu, tau, 0.05)
        assert np.allclose(np.concatenate((e, n)), p.x, rtol=1e-12, atol=1e-12)
    e0, n0 = Predictor(naminow)(eta, nu, tau, 0.0)
    assert e0 is eta and n0 is nu
