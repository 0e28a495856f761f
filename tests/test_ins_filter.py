"""MPC1's Kalman filter on the INS (``controllers.ins_filter``): the same on both kernel paths,
less noise than the INS on a real run, clear errors for bad settings, and the noise-driven
tracking error of ``mpc1-robust`` cut in closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.controllers.ins_filter import DisturbanceEKF
from auv_hil.controllers.tuning import FilterSettings
from auv_hil.errors import ConfigError
from auv_hil.sim.plant import INS, Plant, hold_and_step

SIGMA = FilterSettings().ins_sigma


def _noisy_run(model, n: int = 300):
    """The realistic INS on a vehicle following a drifting dock under a current, driven by the
    PID benchmark: (truth, measurements, applied wrenches), one row per control period."""
    from auv_hil.offline.tracking import TrackCase, case_scenario, sample

    kind, p = sample(1, 0)[0]
    sc = case_scenario(TrackCase(0, kind, tuple(sorted(p.items())),
                                 "max-current-realistic-ins", "pid-dp", "given"))
    plant, ins = Plant.for_scenario(sc, model), INS.for_scenario(sc, 7)
    ctrl = make_controller("pid-dp", model, sc.Ts)
    xs, zs, taus = [], [], []
    tau = np.zeros(6)
    for k in range(n):
        t = k * sc.Ts
        z = ins.measure(plant.x)
        zs.append(z)
        xs.append(plant.x.copy())
        taus.append(tau)
        ctrl.target_velocity = sc.ref_velocity(t)
        tau = ctrl.step(t, z[:6], z[6:], sc.eta_ref(t))
        hold_and_step(plant, tau, tau, sc.substeps, 0)
    return np.array(xs), np.array(zs), np.array(taus), sc.Ts


def test_the_compiled_filter_is_the_numpy_reference(naminow):
    xs, zs, taus, Ts = _noisy_run(naminow, 120)
    a = DisturbanceEKF(naminow, Ts, SIGMA, 0.003, 0.1, "numpy")
    b = DisturbanceEKF(naminow, Ts, SIGMA, 0.003, 0.1, "compiled")
    for z, tau in zip(zs, taus, strict=True):
        ea, na = a.update(z[:6], z[6:], tau)
        eb, nb = b.update(z[:6], z[6:], tau)
    np.testing.assert_allclose(eb, ea, atol=1e-7)
    np.testing.assert_allclose(nb, na, atol=1e-6)
    np.testing.assert_allclose(b.P, a.P, atol=1e-8)


def test_the_filter_has_less_noise_than_the_ins(naminow):
    """1 mm / 5 mm/s of white INS noise: after the first 5 s the filtered velocity is at least
    2x closer to the truth than the INS's, and the position at least 1.4x."""
    xs, zs, taus, Ts = _noisy_run(naminow)
    f = DisturbanceEKF(naminow, Ts, SIGMA, 0.003, 0.1)
    est = np.array([np.concatenate(f.update(z[:6], z[6:], tau))
                    for z, tau in zip(zs, taus, strict=True)])
    k = slice(50, None)
    rms = lambda a: np.sqrt(np.mean(a[k] ** 2, axis=0))  # noqa: E731
    meas, filt = rms(zs - xs), rms(est - xs)
    assert np.all(filt[6:9] < 0.5 * meas[6:9]), (filt[6:9], meas[6:9])
    assert np.all(filt[:3] < meas[:3] / 1.4), (filt[:3], meas[:3])


@pytest.mark.parametrize("kw, what", [
    ({"ins_sigma": (1e-3,) * 11}, "ins_sigma"),
    ({"ins_sigma": (0.0,) * 12}, "ins_sigma"),
    ({"jerk": -1.0}, "jerk"),
    ({"current_rate": float("nan")}, "current_rate"),
])
def test_bad_filter_settings_are_refused_by_name(naminow, kw, what):
    s = {"ins_sigma": SIGMA, "jerk": 0.003, "current_rate": 0.1} | kw
    with pytest.raises(ConfigError, match=what):
        DisturbanceEKF(naminow, 0.1, s["ins_sigma"], s["jerk"], s["current_rate"])


@pytest.mark.slow
def test_the_filter_cuts_mpc1_robusts_noise_driven_error_on_a_moving_dock():
    """A dock drifting 0.26 m/s under a 0.28 m/s current, the realistic INS: the vehicle's
    RMS error while following, against the dock's true motion, is at most 0.6x of the same
    controller's without the filter (measured: 0.92 against 2.55 mm)."""
    from auv_hil.offline.tracking import TrackCase, run_case, sample

    kind, p = sample(1, 0)[0]
    case = TrackCase(0, kind, tuple(sorted(p.items())), "max-current-realistic-ins",
                     "mpc1-robust", "given")
    with_filter = run_case(case)["rms_pos_mm"]
    from auv_hil.controllers import tuning

    preset = tuning.PRESETS["mpc1-robust"]
    try:
        tuning.PRESETS["mpc1-robust"] = (preset[0], preset[1].with_(ins_filter=None))
        without = run_case(case)["rms_pos_mm"]
    finally:
        tuning.PRESETS["mpc1-robust"] = preset
    assert with_filter < 0.6 * without, (with_filter, without)


def test_mpc1_robust_carries_the_filter_and_the_paper_mpc1_does_not(naminow):
    assert make_controller("mpc1-robust", naminow, 0.1).inner.ins_filter is not None
    assert make_controller("mpc1", naminow, 0.1).ins_filter is None
