"""Analytic closed forms for the plant: terminal velocities and the RK4 error order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_hil.errors import NumericalError
from auv_hil.model.current import Current
from plant_sim.plant import INS, Plant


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
    for m in (remus, naminow):
        a = Plant(m, cur, 0.01, np.zeros(6), nu0)
        b = Plant(m, cur, 0.01, np.zeros(6), nu0, compiled=False)
        a.step(tau, 500)
        b.step(tau, 500)
        assert np.allclose(a.x, b.x, rtol=1e-12, atol=1e-12)


def test_compiled_plant_refuses_pitch_singularity(naminow):
    p = Plant(naminow, Current(), 0.01, np.array([0, 0, 0, 0, 1.55, 0]),
              np.array([0, 0, 0, 0, 1.0, 0]))
    with pytest.raises(NumericalError):
        p.step(np.zeros(6), 100)
    assert np.all(np.isfinite(p.x)) and abs(p.x[4]) < math.pi / 2
