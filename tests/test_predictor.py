"""The delay predictor integrates the nominal model; it converges to a finer integration, and
the compiled and numpy kernels agree."""

from __future__ import annotations

import numpy as np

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
