"""Properties of the Fossen model: inertia, Coriolis, damping, kinematics, restoring forces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_hil.errors import NumericalError
from auv_hil.model.dynamics import coriolis_a, coriolis_rb, damping, restoring
from auv_hil.model.kinematics import J, Rzyx
from auv_hil.model.lpv import lpv_matrices

vec6 = st.lists(st.floats(-3, 3, allow_nan=False), min_size=6, max_size=6).map(np.array)
angle = st.floats(-math.pi, math.pi)
pitch = st.floats(-1.5, 1.5)


@pytest.mark.parametrize("name", ["naminow", "remus"])
def test_inertia_symmetric_positive_definite(name, request):
    M = request.getfixturevalue(name).M
    assert np.allclose(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0


def test_added_mass_sign_convention(naminow):
    # M_A = -[derivatives]: the surge entry is +6 kg, the sway-yaw coupling is -Y_rdot = -28.3
    assert naminow.M_A[0, 0] == pytest.approx(6.0)
    assert naminow.M_A[1, 5] == pytest.approx(-28.3)
    assert naminow.M[1, 1] == pytest.approx(1940 / 9.8 + 230)


@settings(max_examples=200, deadline=None)
@given(nu=vec6)
def test_coriolis_does_no_work(naminow, remus, nu):
    for m in (naminow, remus):
        assert abs(nu @ coriolis_rb(m, nu) @ nu) < 1e-9 * (1 + nu @ nu) ** 2
        assert abs(nu @ coriolis_a(m, nu) @ nu) < 1e-9 * (1 + nu @ nu) ** 2


@settings(max_examples=200, deadline=None)
@given(nu=vec6)
def test_damping_dissipates(naminow, remus, bluerov, nu):
    for m in (naminow, remus, bluerov):
        assert nu @ damping(m, nu) @ nu >= -1e-12


def test_linear_damping_is_in_the_model(naminow, bluerov):
    """D(nu) = D_L + D_n(nu) (Fossen 2011, eq. 7.12): at a slow surge u the BlueROV2's surge
    damping force is -(X_u u + X_uu |u| u), the file's -13.7 kg/s and -141 kg/m; the Naminow-D
    has no linear term, so at u -> 0 its damping force vanishes quadratically."""
    u = 1e-3
    nu = np.array([u, 0, 0, 0, 0, 0.0])
    veh = bluerov.vehicle
    Xu, Xuu = veh.linear_damping["Xu"], veh.damping["Xuu"]
    assert (damping(bluerov, nu) @ nu)[0] == pytest.approx(-(Xu * u + Xuu * abs(u) * u))
    assert abs((damping(naminow, nu) @ nu)[0]) < 1e-3 * abs(Xuu) * u
    assert np.array_equal(bluerov.lin, [veh.linear_damping.get(k, 0.0) for k in
                                        ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")])


def test_roll_damping_uses_p_not_q(naminow):
    D = damping(naminow, np.array([0, 0, 0, 0.0, 2.0, 0]))
    assert D[3, 3] == 0.0
    D = damping(naminow, np.array([0, 0, 0, 2.0, 0.0, 0]))
    assert D[3, 3] == pytest.approx(0.63 * 2.0)


@settings(max_examples=200, deadline=None)
@given(phi=angle, theta=pitch, psi=angle)
def test_rotation_orthonormal(phi, theta, psi):
    R = Rzyx(phi, theta, psi)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    Jm = J(np.array([0, 0, 0, phi, theta, psi]))
    assert np.allclose(Jm[:3, :3], R)


def test_J_refuses_pitch_near_singularity():
    with pytest.raises(NumericalError, match="pitch"):
        J(np.array([0, 0, 0, 0, math.pi / 2 - 1e-3, 0]), margin=0.01)
    J(np.array([0, 0, 0, 0, math.pi / 2 - 0.02, 0]), margin=0.01)  # outside the margin: fine


def test_restoring_matches_fossen_4_6_by_hand(remus, naminow):
    # REMUS: W = 30.48 * 9.81 = 299.0088 N, B = 306 N, z_g = 0.0196 m, CB at the origin.
    phi, theta = 0.3, -0.2
    W, B, zg = 30.48 * 9.81, 306.0, 0.0196
    c, s = math.cos, math.sin
    expected = [(W - B) * s(theta), -(W - B) * c(theta) * s(phi), -(W - B) * c(theta) * c(phi),
                zg * W * c(theta) * s(phi), zg * W * s(theta), 0.0]
    got = restoring(remus, np.array([0, 0, 0, phi, theta, 0.7]))
    assert np.allclose(got, expected, atol=1e-12)
    # Naminow-D level: heave row is -(W - B) cos(theta) cos(phi) = +59 N (buoyant), not sin(phi)
    g0 = restoring(naminow, np.zeros(6))
    assert g0[2] == pytest.approx(59.0)
    assert np.allclose(g0[[0, 1, 3, 4, 5]], 0.0)


def test_lpv_matrices_at_rest(naminow):
    A, B, w, H = lpv_matrices(naminow, np.zeros(6), np.zeros(6), 0.1)
    assert np.allclose(A, np.eye(6))           # no Coriolis or damping at rest
    assert np.allclose(B, np.linalg.inv(naminow.M) * 0.1)
    assert np.allclose(w, -np.linalg.inv(naminow.M) @ restoring(naminow, np.zeros(6)) * 0.1)
    assert np.allclose(H, np.eye(6) * 0.1)


def test_packed_layout_covers_the_vector_once(naminow):
    from auv_hil.model import compiled as mc

    p = mc.pack_model(naminow)
    assert p.shape == (mc.SIZE,) and np.all(np.isfinite(p))
    used = np.zeros(mc.SIZE, int)
    for f in (mc.MINV, mc.M_RB, mc.M_A, mc.W, mc.B, mc.R_G, mc.R_B, mc.DAMP, mc.SIN_MARGIN,
              mc.LIN, mc.HULL_BOX, mc.HULL_H):
        used[f] += 1
    assert np.all(used == 1)
    assert np.array_equal(p[mc.M_A].reshape(6, 6), naminow.M_A)
    assert np.array_equal(p[mc.DAMP], [naminow.dmp[k] for k in mc.DAMPING_KEYS])
    assert p[mc.B] - p[mc.W] == pytest.approx(59.0)


@settings(max_examples=100, deadline=None)
@given(nu=vec6, phi=angle, theta=pitch, psi=angle)
def test_compiled_model_kernels_equal_the_reference(naminow, remus, bluerov, nu, phi, theta,
                                                     psi):
    """One compiled kernel per model term (used by the plant and the controllers) against the
    numpy reference: C(nu) (eq. 3.46), D(nu), J(eta) (eqs. 2.18, 2.29), g(eta) (eq. 4.6)."""
    from auv_hil.model import compiled as mc
    from auv_hil.model.dynamics import m2c

    eta = np.array([1.0, -2.0, 3.0, phi, theta, psi])
    for m in (naminow, remus, bluerov):
        p = mc.pack_model(m)
        C = np.zeros((6, 6))
        mc.coriolis_add(m.M_RB, nu, C)
        assert np.allclose(C, m2c(m.M_RB, nu), rtol=1e-12, atol=1e-12)
        C[:] = 0.0
        mc.damping_add(p, nu, C)
        assert np.array_equal(C, damping(m, nu))
        Jm = np.empty((6, 6))
        assert mc.kinematics(p, eta, Jm)
        assert np.array_equal(Jm, J(eta, m.pitch_margin))
        g = np.empty(6)
        mc.restoring(p, eta, g)
        assert np.array_equal(g, restoring(m, eta))


def test_compiled_kinematics_refuses_the_pitch_singularity(naminow):
    from auv_hil.model import compiled as mc

    p = mc.pack_model(naminow)
    assert not mc.kinematics(p, np.array([0, 0, 0, 0, math.pi / 2 - 1e-3, 0]), np.empty((6, 6)))


# -- the Euler angles <-> unit quaternion round trip (Fossen 2011, eqs. 2.77 and 2.83) --------
half_open = st.floats(-math.pi, math.pi, exclude_min=True)
# |theta| <= 1.55 rad: 1.2 deg from gimbal lock, where phi and psi are still one split
away_from_lock = st.floats(-1.55, 1.55)
quat = (st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).map(np.array)
        .filter(lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q)))


def _wrapped(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@settings(max_examples=200, deadline=None, derandomize=True)   # seeded
@given(half_open, away_from_lock, half_open)
def test_euler_to_quaternion_and_back(phi, theta, psi):
    from auv_hil.model.kinematics import Rquat, euler2q, q2euler
    q = euler2q(phi, theta, psi)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    assert np.allclose(Rquat(q), Rzyx(phi, theta, psi), atol=1e-12)   # the same attitude
    back = q2euler(q)
    assert -math.pi < back[0] <= math.pi and -math.pi < back[2] <= math.pi   # the INS's ranges
    # the same angles, up to a whole turn (+pi and -pi are one roll or yaw)
    assert np.allclose(_wrapped(back - [phi, theta, psi]), 0.0, atol=1e-9), (back, phi, psi)


@settings(max_examples=200, deadline=None, derandomize=True)   # seeded
@given(quat)
def test_quaternion_to_euler_and_back(q):
    """Any unit quaternion, gimbal lock included: the angles give the same rotation, and so q
    back up to its sign (q and -q are one attitude)."""
    from auv_hil.model.kinematics import Rquat, euler2q, q2euler
    e = q2euler(q)
    assert np.all(np.isfinite(e)) and abs(e[1]) <= math.pi / 2
    assert np.allclose(Rzyx(*e), Rquat(q), atol=1e-7)
    q2 = euler2q(*e)
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-7, (q, q2)


@pytest.mark.parametrize("q", [[0.0, 0.5 ** 0.5, 0.0, 0.5 ** 0.5],     # pitched up, upside down
                               [0.5 ** 0.5, 0.0, 0.5 ** 0.5, 0.0],     # nose straight up
                               [0.5, -0.5, 0.5, 0.5]])                 # nose up, turned
def test_gimbal_lock_keeps_the_heading(q):
    """At theta = +-pi/2 the rotation about the vertical is all in psi (phi = 0), not lost."""
    from auv_hil.model.kinematics import Rquat, q2euler
    e = q2euler(np.array(q))
    assert abs(abs(e[1]) - math.pi / 2) < 1e-7 and e[0] == 0.0
    assert np.allclose(Rzyx(*e), Rquat(np.array(q)), atol=1e-7)
