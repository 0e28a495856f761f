"""The free surface: buoyancy and thrust scale with the submerged part of the hull
(``dynamics.submerged_fraction``), so a buoyant hull floats with its reserve buoyancy out of
the water and nothing lifts it out; the sensors read the surface, never above it; a run that
breaks the surface while its target is under water is *broached*."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_hil.model.current import Current
from auv_hil.model.dynamics import submerged_fraction
from auv_hil.offline.metrics import divergence
from auv_hil.sim.plant import INS, Plant


def test_submerged_fraction_of_a_box_and_a_cylinder(naminow, bluerov):
    h = bluerov.hull_height                               # box
    assert submerged_fraction(bluerov, h) == 1.0
    assert submerged_fraction(bluerov, 0.0) == pytest.approx(0.5)
    assert submerged_fraction(bluerov, -0.25 * h) == pytest.approx(0.25)
    assert submerged_fraction(bluerov, -h) == 0.0
    d = naminow.hull_height                               # horizontal cylinder
    assert submerged_fraction(naminow, 0.0) == pytest.approx(0.5)
    # a quarter of the diameter under water: segment angle 2 acos(1/2) = 2 pi / 3
    a = 2 * math.pi / 3
    quarter = (a - math.sin(a)) / (2 * math.pi)
    assert submerged_fraction(naminow, -0.25 * d) == pytest.approx(quarter)
    assert submerged_fraction(naminow, 0.5 * d) == 1.0 and submerged_fraction(naminow, -d) == 0.0


@settings(max_examples=200, deadline=None)
@given(depth=st.floats(-1.0, 1.0))
def test_compiled_submerged_fraction_equals_the_reference(naminow, bluerov, depth):
    from auv_hil.model import compiled as mc

    for m in (naminow, bluerov):
        f = submerged_fraction(m, depth)
        assert mc.submerged_fraction(mc.pack_model(m), depth) == pytest.approx(f, abs=1e-15)
        assert 0.0 <= f <= 1.0


def _left_alone(model, depth0: float, seconds: float, tau=(0.0,) * 6, kernels="compiled"):
    p = Plant(model, Current(), 0.01, np.array([0, 0, depth0, 0, 0, 0.0]), np.zeros(6),
              kernels=kernels, surface_z=0.0)
    zs = []
    for _ in range(int(seconds / 0.1)):
        p.step(np.asarray(tau, float), 10)
        zs.append(p.x[2])
    return p, np.array(zs)


def test_a_buoyant_hull_left_alone_floats_with_its_reserve_buoyancy(naminow):
    """The Naminow-D (B - W = 59 N) released 2 m down, no wrench (a failsafe): it rises, then
    floats where the submerged part carries its weight, f = W / B = 0.970 (the CB 0.14 m deep,
    the top of its 0.324 m hull 2 cm out); it never leaves the water. Only the quadratic heave
    damping settles it (no wave-making term), so after 2 minutes it still bobs by a few mm."""
    p, zs = _left_alone(naminow, 2.0, 120.0)
    d = naminow.hull_height
    assert zs.min() > -0.5 * d                                  # never out of the water
    f_end = submerged_fraction(naminow, p.x[2])
    assert f_end == pytest.approx(naminow.W / naminow.B, abs=2e-3)
    last = zs[-200:]                                            # the last 20 s
    assert last.max() - last.min() < 0.02 and 0.12 < last.mean() < 0.16
    assert p.surface_s > 60.0 and p.at_surface


def test_full_upward_thrust_never_lifts_the_hull_out(bluerov):
    """The BlueROV2 (1 N heavy, its CG below its CB: it stays level) under its four vertical
    T200s at full thrust up, 206 N, 1.6x its weight: thrusters in air push nothing, so the
    hull rides high, where f (B + 206 N) = W, f = 0.39, and some of it stays in the water."""
    p, zs = _left_alone(bluerov, 1.0, 30.0, tau=[0, 0, -4 * 51.48, 0, 0, 0])
    assert zs.min() > -0.5 * bluerov.hull_height
    f = bluerov.W / (bluerov.B + 4 * 51.48)
    assert submerged_fraction(bluerov, zs[-1]) == pytest.approx(f, abs=0.01)
    assert abs(p.x[3]) < 1e-6 and abs(p.x[4]) < 1e-6


def test_numpy_and_compiled_agree_through_the_surface(naminow):
    a, za = _left_alone(naminow, 0.5, 10.0, tau=[0, 0, -200.0, 0, 0, 0])
    b, zb = _left_alone(naminow, 0.5, 10.0, tau=[0, 0, -200.0, 0, 0, 0], kernels="numpy")
    assert np.allclose(a.s, b.s, rtol=0, atol=1e-9) and np.allclose(za, zb, atol=1e-9)
    assert za.min() < 0.1          # the run did go through the waterline


def test_the_ins_reads_the_surface_never_above_it():
    ins = INS(np.full(12, 0.01), seed=3, surface_z=0.0)
    x = np.zeros(12)
    x[2] = -0.05                    # the CB 5 cm above the water: the pressure sensor reads 0
    zs = [ins.measure(x)[2] for _ in range(200)]
    assert min(zs) == 0.0
    deep = np.zeros(12)
    deep[2] = 3.0
    assert abs(INS(np.zeros(12), 1, surface_z=0.0).measure(deep)[2] - 3.0) == 0.0


def test_broached_is_a_divergence_only_when_the_target_is_under_water():
    t = np.arange(0, 10.0, 0.1)
    x = np.zeros((len(t), 12))
    x[:, 2] = np.linspace(1.0, -0.2, len(t))   # rising through the surface
    ref = np.zeros((len(t), 6))
    ref[:, 2] = 1.0
    reason, at = divergence(t, x, ref, broach_z=0.1)
    assert reason == "broached" and at == pytest.approx(t[np.argmax(x[:, 2] < 0.1)])
    ref[:, 2] = -0.3                           # asked for the surface: no divergence
    assert divergence(t, x, ref, broach_z=0.1) == (None, None)
    assert divergence(t, x, np.full((len(t), 6), 1.0) * [0, 0, 1, 0, 0, 0]) == (None, None)
