"""MPC1 scheduled along the preview (``auv_hil.controllers.scheduled``, S1-S2, F1): the
prediction reduces to eq. (19)'s integrated form when nothing moves, the feed-forward makes the
model follow the rows exactly, the trapezoid predicts an accelerating hull, and the preset
follows the campaign's fastest heave closer than the frozen model did."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.controllers.mpc1 import velocity_form_prediction
from auv_hil.controllers.scheduled import (
    node_velocities,
    scheduled_prediction,
    terminal_target,
)
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import nu_dot
from auv_hil.model.lpv import jacobian_A, lpv_matrices

TS, N, NU = 0.1, 20, 2


ETA = np.array([0.0, 0.0, 0.0, 0.05, 0.2, 2.0])    # tilted and turned: H is not Ts I


def _pair(model, nu):
    m = lpv_matrices(model, ETA, nu, TS)
    return m.B, m.H


def test_held_model_without_feed_forward_is_the_integrated_eq_19(naminow):
    """All A_j equal, Euler's position update, no rows: the free response and the move
    matrix are ``mpc1``'s integrated prediction (eq. 19 with dy integrated)."""
    nu = np.array([0.3, -0.1, 0.2, 0.01, 0.02, -0.05])
    B, H = _pair(naminow, nu)
    A = jacobian_A(naminow, nu, TS)
    x0 = np.concatenate((np.full(6, 1e-3), H @ nu, np.array([1.0, -2.0, 3.0, 0.1, 0.0, 2.0])))
    pr = scheduled_prediction([A] * N, B, H, x0, N, NU, 0.0, None)
    ref = velocity_form_prediction(A, B, H, N, NU, integrated=True)
    free = ref.Phi @ np.concatenate((x0[:6], x0[12:])) + ref.Psi @ x0[6:12]
    assert np.allclose(pr.free.ravel(), free, atol=1e-12)
    assert np.allclose(pr.G, ref.Gamma, atol=1e-12)
    assert np.allclose(pr.xN[:6], ref.PhiN @ np.concatenate((x0[:6], x0[12:])), atol=1e-12)
    assert not pr.ff.any()


@pytest.mark.parametrize("w", [0.0, 0.5])
def test_feed_forward_makes_the_model_follow_the_rows(naminow, w):
    """From a state on the reference, the moves of (F1) make the scheduled model follow a
    reference that accelerates in every axis and crosses the heading seam: exactly with
    Euler's update on any rows, and with the trapezoid on rows of constant acceleration (its
    node velocities are then exact)."""
    k = np.arange(-1, N + 2) * TS
    v0 = np.array([0.2, -0.1, 0.3, 0.01, -0.02, 0.2])
    acc = np.array([0.05, 0.02, -0.3, 0.0, 0.01, 0.03])
    rows = np.array([1.0, 2.0, 0.5, 0.0, 0.0, 3.1]) + np.outer(k, v0) + 0.5 * np.outer(k ** 2, acc)
    rows[:, 5] = np.remainder(rows[:, 5] + np.pi, 2 * np.pi) - np.pi
    B, H = _pair(naminow, v0)
    nubar = node_velocities(rows, H, w)
    As = [jacobian_A(naminow, v, TS) for v in nubar[1:N + 1]]
    # on the reference at k: dnu_k = dnubar_0, dy_k = H nubar_{-1}, y_k = r_k
    x0 = np.concatenate((nubar[1] - nubar[0], H @ nubar[0], rows[1]))
    pr = scheduled_prediction(As, B, H, x0, N, NU, w, nubar)
    err = pr.free - rows[2:N + 2]
    err[:, 3:] -= 2 * np.pi * np.round(err[:, 3:] / (2 * np.pi))
    assert np.abs(err).max() < 1e-9
    # ... and ends on the reference's own terminal state, which the QP prices it against
    eT = pr.xN - terminal_target(rows, nubar, rows[2:N + 2], H, w)
    eT[15:] -= 2 * np.pi * np.round(eT[15:] / (2 * np.pi))
    assert np.abs(eT).max() < 1e-9
    assert np.abs(pr.ff).max() > 1.0                     # the moves are real wrench changes


def test_compiled_scheduled_prediction_and_step_equal_the_reference(naminow):
    """The compiled twins (``compiled.scheduled_As``, ``compiled.scheduled_prediction``) give
    the numpy path's prediction, and mpc1-robust's step is the same wrench on both kernels."""
    from auv_hil.controllers import compiled
    from auv_hil.controllers.scheduled import feedforward_moves, schedule
    from auv_hil.model.packing import pack_model

    k = np.arange(-1, N + 2) * TS
    rows = np.array([0.5, 0.2, 1.0, 0.0, 0.0, -3.0]) + np.outer(k, [0.2, 0.1, -0.1, 0, 0, -0.3])
    rows[:, 2] += 0.3 * np.sin(1.2 * k)
    nu = np.array([0.25, 0.05, -0.1, 0.01, 0.0, -0.3])
    B, H = _pair(naminow, nu)
    nubar = node_velocities(rows, H, 0.5)
    As = schedule(lambda v: jacobian_A(naminow, v, TS), nu, nubar, N)
    Asc = compiled.scheduled_As(pack_model(naminow), nu, np.ascontiguousarray(nubar[1:N + 1]), TS)
    np.testing.assert_allclose(Asc, np.array(As), rtol=0, atol=1e-10)
    x0 = np.concatenate((np.full(6, 1e-3), H @ nu, rows[1]))
    ref = scheduled_prediction(As, B, H, x0, N, NU, 0.5, nubar)
    ff = feedforward_moves(Asc, B, nubar, N)
    free, G, xN, GT = compiled.scheduled_prediction(Asc, B, H, x0, N, NU, 0.5, ff)
    for a, b in ((free, ref.free), (G, ref.G), (xN, ref.xN), (GT, ref.GT), (ff, ref.ff)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    taus = []
    for kernels in ("compiled", "numpy"):
        c = make_controller("mpc1-robust", naminow, TS, kernels=kernels)
        for i in range(3):
            tau = c.step(TS * i, rows[1] + 0.01 * i, nu, np.array([1.0, 0.5, 1.2, 0, 0, 2.9]))
        taus.append(tau)
    np.testing.assert_allclose(taus[0], taus[1], rtol=1e-6, atol=1e-5)


def test_the_trapezoid_predicts_an_accelerating_hull(naminow):
    """Two periods of a constant heave force from 0.2 m/s: Euler's position update mispredicts
    the depth by ~ a Ts^2 / 2 a period, the trapezoid by far less (the plant: eq. 2 at 1 ms)."""
    nu = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    tau = np.array([0.0, 0.0, 300.0, 0.0, 0.0, 0.0])
    # the velocity form moves from the wrench that holds nu: 300 N of heave on top of it
    hold = -naminow.M @ nu_dot(naminow, np.zeros(6), nu, np.zeros(6), np.zeros(6))
    v, z, dt = nu.copy(), 0.0, 1e-3
    for _ in range(200):
        v2 = v + dt * nu_dot(naminow, np.zeros(6), v, hold + tau, np.zeros(6))
        z += dt * 0.5 * (v[2] + v2[2])
        v = v2
    B, H = _pair(naminow, nu)
    A = jacobian_A(naminow, nu, TS)
    out = {}
    for w in (0.0, 0.5):
        x0 = np.concatenate((np.zeros(6), H @ nu, np.zeros(6)))
        pr = scheduled_prediction([A] * 2, B, H, x0, 2, 1, w, None)
        # the move that takes the held wrench (zero) to tau, through the QP's first variable
        out[w] = (pr.free[1] + pr.G[6:12] @ tau)[2]
    err_euler, err_trap = abs(out[0.0] - z), abs(out[0.5] - z)
    assert err_euler > 5e-3
    assert err_trap < err_euler / 5, (err_euler, err_trap)


def test_scheduling_needs_the_integrated_jacobian_model(naminow):
    with pytest.raises(ConfigError, match="scheduling 'preview' needs"):
        make_controller("mpc1", naminow, TS, scheduling="preview")
    with pytest.raises(ConfigError, match="need scheduling 'preview'"):
        make_controller("mpc1", naminow, TS, feedforward=True)
    with pytest.raises(ConfigError, match="scheduling must be"):
        make_controller("mpc1-robust", naminow, TS, scheduling="sometimes")
    with pytest.raises(ConfigError, match="position_update must be"):
        make_controller("mpc1-robust", naminow, TS, position_update="rk4")


@pytest.mark.slow
def test_mpc1_robust_follows_the_fastest_heave_closer_than_the_frozen_model():
    """Campaign dock 41 (0.3 m at 0.195 Hz under a (0.35, -0.18) m/s current, the paper's
    INS, the velocity given): the scheduled, fed-forward preset follows it to 3.7 mm RMS
    (measured), the frozen model with Euler's update to 7.2 mm with the same estimate of the
    dock's acceleration (9.0 mm with the smoothed difference it had before)."""
    from auv_hil.model.dynamics import Model
    from auv_hil.model.vehicle import load_vehicle
    from auv_hil.offline.closed_loop import run_closed_loop
    from auv_hil.offline.metrics import errors
    from auv_hil.offline.tracking import TrackCase, case_scenario, sample

    kind, p = sample(42, 0)[41]
    assert kind == "heave" and p["frequency"] > 0.19
    sc = case_scenario(TrackCase(41, kind, tuple(sorted(p.items())), "max-current",
                                 "mpc1-robust", "given"))
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    rms = {}
    for name, over in (("scheduled", {}), ("frozen", dict(scheduling="frozen",
                                                          position_update="euler",
                                                          feedforward=False))):
        log = run_closed_loop(sc, model, make_controller("mpc1-robust", model, sc.Ts, **over),
                              give_velocity=True)
        e = errors(log.x, log.ref)
        fol = (log.t >= 15) & (log.t <= 30)
        rms[name] = float(np.sqrt(np.mean(np.sum(e[fol, :3] ** 2, axis=1))))
        assert np.abs(log.x[:, 3:5]).max() < 0.05
    assert rms["scheduled"] < 5e-3, rms
    assert rms["scheduled"] < 0.6 * rms["frozen"], rms
