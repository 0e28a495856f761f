"""ArduSub's thrusters as vehicle data: the tables validated, the PWM -> wrench map against
ArduSub's factor table, ArduSub's MANUAL mixer against the PWM the firmware sent in the recorded
exchange, and the thruster scale that inverts it."""

from __future__ import annotations

import numpy as np
import pytest
from ardusub_exchange import labelled, stick

from auv_hil.errors import ConfigError
from auv_hil.link.ardusub_mixer import ThrusterScale, manual_to_pwm
from auv_hil.model.thrusters import factor_table, factor_wrench, thrusters_from_section
from auv_hil.model.tomlcheck import Section
from auv_hil.model.vehicle import load_vehicle


# -- thrusters as data --------------------------------------------------------------------------
def _thr(**over) -> dict:
    t = {"frame": "vectored_6dof", "layout": "factors", "curve": "quadratic",
         "max_thrust": {"value": 51.48, "unit": "N", "source": "s"},
         "pwm_neutral": {"value": 1500.0, "unit": "us", "source": "s"},
         "pwm_half_range": {"value": 400.0, "unit": "us", "source": "s"},
         "deadband": {"value": 25.0, "unit": "us", "source": "s"},
         "mount_radius": {"value": 0.25, "unit": "m", "source": "s"}}
    t.update(over)
    return {k: v for k, v in t.items() if v is not None}


def _geometry(flip: int | None = None) -> dict:
    """A BlueROV2-like geometry: horizontal thrusters at 45 deg, vertical ones pushing down."""
    c = 2 ** -0.5
    motors = [((0.15, 0.1, 0), (-c, c, 0)), ((0.15, -0.1, 0), (-c, -c, 0)),
              ((-0.15, 0.1, 0), (c, c, 0)), ((-0.15, -0.1, 0), (c, -c, 0)),
              ((0.12, 0.22, 0), (0, 0, 1)), ((0.12, -0.22, 0), (0, 0, 1)),
              ((-0.12, 0.22, 0), (0, 0, 1)), ((-0.12, -0.22, 0), (0, 0, 1))]
    if flip is not None:
        p, dvec = motors[flip]
        motors[flip] = (p, tuple(-v for v in dvec))
    return _thr(layout="geometry", mount_radius=None, geometry_source="test",
                motor=[{"position": list(p), "direction": list(dv)} for p, dv in motors])


def test_thruster_tables_are_validated():
    th = thrusters_from_section(Section(_thr(), "t.toml", "thrusters"))
    assert th.n == 8 and th.frame_config == 2
    cases = [(_thr(frame="hexa"), "frame"), (_thr(deadband={"value": 400.0, "unit": "us",
                                                            "source": "s"}), "deadband"),
             (_thr(max_thrust={"value": 51.0, "unit": "kgf", "source": "s"}), "unit"),
             (_thr(max_thrust={"value": -1.0, "unit": "N", "source": "s"}), "max_thrust"),
             (_thr(curve="cubic"), "curve"), (_thr(extra=1), "unknown key"),
             (_thr(layout="geometry", mount_radius=None, geometry_source="x",
                   motor=[{"position": [0, 0, 0], "direction": [1, 0, 0]}]), "need 8"),
             (_geometry() | {"motor": [{"position": [0, 0, 0], "direction": [2, 0, 0]}] * 8},
              "unit vector"),
             (_geometry(flip=2), "thruster 3 pushes")]
    for data, msg in cases:
        with pytest.raises(ConfigError, match=msg):
            thrusters_from_section(Section(data, "t.toml", "thrusters"))
    geo = thrusters_from_section(Section(_geometry(), "t.toml", "thrusters"))
    assert geo.layout == "geometry" and geo.A.shape == (6, 8)


def test_vehicles_with_thrusters():
    blue, nami = load_vehicle("bluerov2-heavy"), load_vehicle("naminow-d")
    assert blue.thrusters.frame == nami.thrusters.frame == "vectored_6dof"
    assert blue.linear_damping["Xu"] == -13.7 and nami.linear_damping == {}
    assert all(blue.sources[k] for k in ("m", "Xudot", "Xuu", "Xu", "Iz"))
    assert blue.thrusters.sources["max_thrust"] and load_vehicle("remus100").thrusters is None
    # the Naminow-D's assumed set reaches mpc1-robust's limits at ArduSub's default gain 0.5
    full = ThrusterScale(nami.thrusters, 0.5).max_wrench
    assert np.all(full >= [800, 800, 800, 300, 300, 300])


@pytest.mark.parametrize("vehicle", ["bluerov2-heavy", "naminow-d"])
def test_pwm_to_wrench_matches_ardusub_factor_table(vehicle):
    th = load_vehicle(vehicle).thrusters
    F = factor_table("vectored_6dof")
    # each thruster pushes along ArduSub's factors: forces (forward, lateral, -throttle), moments
    # (roll, pitch, yaw) at the mount radius, sign and magnitude
    r = np.abs(th.A[3:]).max()     # the mount radius
    assert np.allclose(th.A, factor_wrench(F, r))
    # the firmware's own PWM for each single-axis stick gives that axis alone, with the sign of
    # the stick and the magnitude the factor table and the thrust curve give
    pwm = labelled()
    for label, axis, sign in (("x+500", 0, 1), ("x-500", 0, -1), ("y+500", 1, 1),
                              ("z900", 2, -1), ("z100", 2, 1), ("t+200", 3, 1),
                              ("s+200", 4, 1), ("r+500", 5, 1)):
        tau = th.wrench(pwm[label])
        o = (np.array(pwm[label]) - 1500) / 400
        col = {0: F[:, 4], 1: F[:, 5], 2: -F[:, 3], 3: F[:, 0] * r, 4: F[:, 1] * r,
               5: F[:, 2] * r}[axis]
        expect = th.max_thrust * np.sum(np.abs(col) * o ** 2)
        assert np.sign(tau[axis]) == sign, (label, tau)
        assert tau[axis] == pytest.approx(sign * expect, rel=1e-12), label
        others = np.delete(tau, axis)
        assert np.all(np.abs(others) <= 1e-9 * abs(tau[axis])), (label, tau)
    # neutral and "no pulse" are no thrust; inside the dead band too
    assert not th.wrench([1500] * 8).any() and not th.wrench([0] * 8).any()
    assert not th.wrench([1520, 1480] * 4).any()


def test_mixer_model_matches_the_firmware():
    th = load_vehicle("bluerov2-heavy").thrusters
    for label, pwm in labelled().items():
        assert tuple(manual_to_pwm(th, stick(label), 0.5).astype(int)) == pwm, label


def test_thruster_scale_inverts_the_mixer():
    th = load_vehicle("bluerov2-heavy").thrusters
    sc = ThrusterScale(th, 0.5)
    assert np.allclose(sc.max_wrench, [51.48, 51.48, 51.48, 51.48, 51.48, 12.87])
    for axis in range(6):
        for frac in (0.1, 0.5, 0.9):
            tau = np.zeros(6)
            tau[axis] = frac * sc.max_wrench[axis] * (-1) ** axis
            axes, clipped = sc.to_manual(tau)
            assert not clipped.any()
            # within the PWM's 1 us step near that output (quadratic curve)
            assert np.allclose(sc.applied(axes), tau, atol=0.02 * sc.max_wrench[axis])
    axes, clipped = sc.to_manual([500.0, 0, 0, 0, 0, 0])
    assert clipped.tolist() == [True, False, False, False, False, False] and axes["x"] == 1000


