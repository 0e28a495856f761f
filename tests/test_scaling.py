"""mpc1-robust follows its vehicle (auv_hil/controllers/scaling.py): unchanged on the
Naminow-D at its own period, and carried to the BlueROV2 by eqs. (S1) and (S2)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.controllers.scaling import scale_tuning, thrust_capacity
from auv_hil.controllers.tuning import MPC1_ROBUST, VEHICLE_SCALED
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model
from auv_hil.model.vehicle import load_vehicle


def _model(name: str) -> Model:
    return Model.from_vehicle(load_vehicle(name))


def test_the_reference_vehicle_at_its_period_gets_the_preset_itself():
    ref, ref_Ts = VEHICLE_SCALED["mpc1-robust"]
    assert scale_tuning(MPC1_ROBUST, _model(ref), ref_Ts, ref, ref_Ts) is MPC1_ROBUST
    ctrl = make_controller("mpc1-robust", _model(ref), ref_Ts)
    assert ctrl.inner.tuning == MPC1_ROBUST


def test_a_mismatched_controller_model_of_the_reference_keeps_the_weights():
    """The campaigns' mismatch varies added mass and damping: the rigid body, and so the
    weights, stay."""
    veh = load_vehicle("naminow-d")
    model = Model.from_vehicle(veh.scaled(1.3, 0.7))
    assert scale_tuning(MPC1_ROBUST, model, 0.1, "naminow-d", 0.1) is MPC1_ROBUST


@pytest.mark.parametrize("Ts", [0.02, 0.05, 0.1])
def test_the_bluerov2_weights_price_the_same_acceleration_change_per_move(Ts):
    ref = _model("naminow-d")
    br = _model("bluerov2-heavy")
    t = scale_tuning(MPC1_ROBUST, br, Ts, "naminow-d", 0.1)
    # (S1): R M_RB^2 is the reference's on every axis, at every Ts
    lhs = np.array(t.R) * np.diag(br.M_RB) ** 2
    rhs = np.array(MPC1_ROBUST.R) * np.diag(ref.M_RB) ** 2
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12)
    # (S2): the limits in proportion to what the thrusters give on each axis
    c, c_ref = thrust_capacity(br.vehicle), thrust_capacity(ref.vehicle)
    np.testing.assert_allclose(np.array(t.limits.tau_max) / c,
                               np.array(MPC1_ROBUST.limits.tau_max) / c_ref, rtol=1e-12)
    # X: four T200 at 45 degrees give 145.6 N; the Naminow-D's 800 N of 2263 N carries over
    # as 51.5 N, what ArduSub's stick gives at its default gain
    assert t.limits.tau_max[0] == pytest.approx(51.48, abs=0.01)
    assert (t.Q, t.N, t.Nu, t.approach) == (MPC1_ROBUST.Q, MPC1_ROBUST.N, MPC1_ROBUST.Nu,
                                            MPC1_ROBUST.approach)


def test_a_bad_period_is_refused():
    with pytest.raises(ConfigError, match="Ts must be > 0"):
        scale_tuning(MPC1_ROBUST, _model("bluerov2-heavy"), 0.0, "naminow-d", 0.1)
