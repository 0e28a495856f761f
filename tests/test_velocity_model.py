"""The velocity increment's model (``auv_hil.model.lpv``, eqs. 13 and 13J): the factored A_k of
the paper against the Jacobian of the velocity update, checked on the vehicle's own dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import compiled, make_controller
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import nu_dot
from auv_hil.model.lpv import jacobian_A, lpv_matrices
from auv_hil.model.packing import pack_model

TS = 0.1


def _increment(model, eta, nu, tau, dt=1e-3, steps=100):
    """nu after ``steps`` explicit steps of dt with tau held, no current (the plant's eq. 2)."""
    v = nu.copy()
    for _ in range(steps):
        v = v + dt * nu_dot(model, eta, v, tau, np.zeros(6))
    return v


def test_jacobian_of_a_heaving_hull_has_no_sway_to_roll_term(naminow):
    """At w = 0.3 m/s the factored A_k couples sway into roll (C_RB + C_A's roll row holds
    (m + M_A[2,2]) w in the sway column); in C(nu) nu that term cancels, and so it does in the
    Jacobian."""
    nu = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    A = lpv_matrices(naminow, np.zeros(6), nu, TS).A
    AJ = jacobian_A(naminow, nu, TS)
    assert abs(A[3, 1]) > 1.0
    assert abs(AJ[3, 1]) < 1e-6


@pytest.mark.parametrize("nu", [
    np.array([0.3, -0.1, 0.25, 0.01, 0.02, -0.05]),
    np.array([-0.2, 0.3, -0.3, -0.02, 0.0, 0.1]),
])
def test_jacobian_predicts_the_next_velocity_increment(naminow, nu):
    """Two control periods of the vehicle's dynamics: dnu_{k+1} = A dnu_k + B dtau_k. The
    Jacobian predicts the hull's increment to second order in dnu; the factored A_k is off by
    first-order terms, more than 10 times as much."""
    eta = np.zeros(6)
    tau0 = np.array([20.0, -10.0, 40.0, 0.5, -2.0, 3.0])
    dtau = np.array([30.0, 15.0, -25.0, 0.2, 1.0, -2.0])
    nu1 = _increment(naminow, eta, nu, tau0)
    nu2 = _increment(naminow, eta, nu1, tau0 + dtau)
    d1, d2 = nu1 - nu, nu2 - nu1
    B = naminow.Minv * TS
    err_j = np.abs(jacobian_A(naminow, nu1, TS) @ d1 + B @ dtau - d2).max()
    err_f = np.abs(lpv_matrices(naminow, eta, nu1, TS).A @ d1 + B @ dtau - d2).max()
    assert err_j < 0.1 * err_f


def test_compiled_jacobian_equals_the_reference(naminow, bluerov):
    for model in (naminow, bluerov):
        nu = np.array([0.3, -0.1, 0.2, 0.01, 0.02, -0.05])
        np.testing.assert_allclose(compiled.jacobian_A(pack_model(model), nu, TS),
                                   jacobian_A(model, nu, TS), rtol=0, atol=1e-13)


def test_mpc1_compiled_and_numpy_agree_on_the_jacobian_model(naminow):
    eta = np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.5])
    nu = np.array([0.2, 0.05, 0.3, 0.01, 0.0, -0.02])
    ref = np.zeros(6)
    taus = []
    for kernels in ("compiled", "numpy"):
        c = make_controller("mpc1", naminow, TS, kernels=kernels, velocity_model="jacobian",
                            output_increment="integrated", dy_from="velocity")
        c.step(0.0, eta, nu, ref)
        taus.append(c.step(TS, eta + 0.01, nu + 0.01, ref))
    np.testing.assert_allclose(taus[0], taus[1], rtol=1e-7, atol=1e-6)


def test_mpc1_moves_on_the_model_it_is_given(naminow):
    """Heaving at 0.3 m/s with a sway error, the two models ask for different wrenches (the
    factored one steers the phantom sway-to-roll coupling), on both kernels alike."""
    eta = np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])
    nu = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    taus = {}
    for model in ("factored", "jacobian"):
        for kernels in ("compiled", "numpy"):
            c = make_controller("mpc1", naminow, TS, kernels=kernels, velocity_model=model,
                                output_increment="integrated", dy_from="velocity")
            c.step(0.0, eta, nu, np.zeros(6))
            taus[model, kernels] = c.step(TS, eta, nu + 0.001, np.zeros(6))
    for model in ("factored", "jacobian"):
        np.testing.assert_allclose(taus[model, "compiled"], taus[model, "numpy"], rtol=1e-7,
                                   atol=1e-6)
    assert np.abs(taus["factored", "numpy"] - taus["jacobian", "numpy"]).max() > 1.0


def test_unknown_velocity_model_is_refused(naminow):
    with pytest.raises(ConfigError, match="velocity_model"):
        make_controller("mpc1", naminow, TS, velocity_model="exact")
