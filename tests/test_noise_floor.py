"""The noise floor of following (tools/noise_floor.py, docs/tracking.md): the analytic floor of
a static feedback loop on the INS's samples, checked against the same loop simulated, and the
tracking case's tuning overrides the sweep uses."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.offline import tracking as tr

_spec = importlib.util.spec_from_file_location(
    "noise_floor", Path(__file__).resolve().parents[1] / "tools" / "noise_floor.py")
noise_floor = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(noise_floor)


def _simulated_rms_mm(Ts, sigma_p, sigma_v, kp, kd, steps=200_000, seed=7):
    """The loop of tools/noise_floor.py run step by step on one axis; the 3-D RMS (mm)."""
    rng = np.random.default_rng(seed)
    n_p, n_v = rng.normal(0, sigma_p, steps), rng.normal(0, sigma_v, steps)
    p = v = 0.0
    acc = 0.0
    for k in range(steps):
        u = -kp * (p + n_p[k]) - kd * (v + n_v[k])
        p, v = p + Ts * v + 0.5 * Ts * Ts * u, v + Ts * u
        if k >= 1000:                       # past the start
            acc += p * p
    return float(np.sqrt(3.0 * acc / (steps - 1000)) * 1e3)


@pytest.mark.parametrize("sigma_p,sigma_v,w", [(1e-3, 5e-3, 6.0), (1e-4, 1e-4, 3.0)])
def test_the_static_floor_is_the_simulated_loops_own_error(sigma_p, sigma_v, w):
    analytic = noise_floor.static_floor_mm(0.1, sigma_p, sigma_v, w * w, 2.0 * w)
    assert analytic == pytest.approx(_simulated_rms_mm(0.1, sigma_p, sigma_v, w * w, 2.0 * w),
                                     rel=0.03)


def test_the_least_floor_is_below_every_pid_bandwidth_and_an_unstable_loop_has_none():
    best, kp, kd = noise_floor.best_static_floor_mm(0.1, 1e-3, 5e-3)
    for w in (2.0, 4.0, 6.0, 8.0, 12.0):
        assert best <= noise_floor.static_floor_mm(0.1, 1e-3, 5e-3, w * w, 2.0 * w) + 1e-9
    assert noise_floor.static_floor_mm(0.1, 1e-3, 5e-3, kp, kd) == pytest.approx(best)
    assert noise_floor.static_floor_mm(0.1, 1e-3, 5e-3, 2000.0, 10.0) == float("inf")


def _line_case(**overrides):
    kind, p = tr.sample(1)[0]
    return tr.TrackCase(0, kind, tuple(sorted(p.items())), "max-current", "pid-dp", "given",
                        tuple(overrides.items()))


def test_a_tracking_case_takes_its_tuning_overrides_and_names_an_unknown_one():
    slow = tr.run_case(_line_case(bandwidth=3.0))["rms_pos_mm"]
    default = tr.run_case(_line_case())["rms_pos_mm"]
    assert slow != pytest.approx(default, rel=1e-3)
    with pytest.raises(ConfigError, match="no_such_field"):
        tr.run_case(_line_case(no_such_field=1.0))
