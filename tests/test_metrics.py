"""How a run is judged (auv_hil.offline.metrics): wrapped angle errors, divergence against the
target being settled to (roll-over, runaway, numerical), the settling time, and a plant failure
in the loop reported, not raised."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_hil.offline.closed_loop import RunLog, run_closed_loop
from auv_hil.offline.metrics import (
    RUNAWAY_M,
    divergence,
    errors,
    metrics,
    segments,
    settle_time,
    wrap,
)

TS = 0.1


def _run(pos: np.ndarray, ref_pos: np.ndarray, att: np.ndarray | None = None,
         ref_att: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, x (n x 12) and ref (n x 6) from position and attitude tracks."""
    n = len(pos)
    x = np.zeros((n, 12))
    ref = np.zeros((n, 6))
    x[:, :3], ref[:, :3] = pos, ref_pos
    if att is not None:
        x[:, 3:6] = att
    if ref_att is not None:
        ref[:, 3:6] = ref_att
    return np.arange(n) * TS, x, ref


def _step_response(d: float, tau_s: float, k_step: int = 50, n: int = 600):
    """First-order approach from the origin to a target d m north, set at instant k_step."""
    t = np.arange(n) * TS
    target = np.where(t >= k_step * TS, d, 0.0)
    xn = np.where(t >= k_step * TS, d * (1 - np.exp(-(t - k_step * TS) / tau_s)), 0.0)
    pos = np.zeros((n, 3))
    ref = np.zeros((n, 3))
    pos[:, 0], ref[:, 0] = xn, target
    return _run(pos, ref)


def test_wrap_is_half_open_at_pi():
    a = np.array([math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 2 * math.pi, 0.3 + 6 *
                  math.pi, -0.3 - 4 * math.pi])
    w = wrap(a)
    assert np.allclose(w, [math.pi, math.pi, -math.pi / 2, math.pi / 2, 0.0, 0.3, -0.3])
    assert np.all((w > -math.pi) & (w <= math.pi))


def test_a_full_roll_is_no_error_and_yaw_across_pi_is_small():
    t, x, ref = _run(np.zeros((2, 3)), np.zeros((2, 3)),
                     att=np.array([[2 * math.pi, 0, 3.1], [-2 * math.pi, 0, -3.1]]),
                     ref_att=np.array([[0, 0, -3.1], [0, 0, 3.1]]))
    e = errors(x, ref)
    assert np.allclose(e[:, 3], 0.0, atol=1e-12)
    assert np.allclose(np.abs(e[:, 5]), 2 * math.pi - 6.2)


def test_a_large_step_that_docks_is_not_divergence():
    # the old rule (|error| > 2 m at any instant) called this 3 m step a runaway at the step
    t, x, ref = _step_response(3.0, 2.0)
    assert segments(ref) == [0, 50]
    assert divergence(t, x, ref) == (None, None)
    st = settle_time(t, x, ref)   # |e| = 3 exp(-t/2) <= 0.05 from t = 2 ln 60 on
    assert st == pytest.approx(2 * math.log(60), abs=TS + 1e-9)


def test_a_steady_offset_is_not_divergence_but_moving_away_is_a_runaway():
    n = 300
    pos = np.zeros((n, 3))
    pos[:, 1] = np.minimum(np.arange(n) * 0.01, 1.5)   # drifts 1.5 m off and stays there
    t, x, ref = _run(pos, np.zeros((n, 3)))
    assert divergence(t, x, ref) == (None, None)
    assert settle_time(t, x, ref) is None
    pos[:, 1] = np.arange(n) * 0.01                    # keeps going: 3 m at the end
    t, x, ref = _run(pos, np.zeros((n, 3)))
    reason, at = divergence(t, x, ref)
    assert reason == "runaway"
    assert at == pytest.approx((RUNAWAY_M + 0.01) / 0.01 * TS, abs=2 * TS)


def test_runaway_is_judged_against_the_target_being_tracked():
    """Out and back: a 2.5 m step out at 10 s, reached at 11 s, then home again at 25 s, from
    2.5 m off: the distance at that step is what the vehicle is judged by, so overshooting home
    by 1 m, or even by 2.6 m, is no runaway; 4.6 m (2.5 m + RUNAWAY_M + 0.1 m) is."""
    n = 400
    pos = np.zeros((n, 3))
    ref = np.zeros((n, 3))
    ref[100:250, 0] = 2.5
    pos[110:251, 0] = 2.5
    pos[251:, 0] = -1.0
    t, x, r = _run(pos, ref)
    assert segments(r) == [0, 100, 250]
    assert divergence(t, x, r) == (None, None)
    pos[300:, 0] = -2.6
    assert divergence(*_run(pos, ref)) == (None, None)
    pos[300:, 0] = -(RUNAWAY_M + 2.5 + 0.1)
    assert divergence(*_run(pos, ref)) == ("runaway", pytest.approx(30.0))


def test_roll_over_and_numerical_and_the_first_reason_wins():
    n = 100
    att = np.zeros((n, 3))
    att[:, 0] = np.linspace(0, 2 * math.pi, n)    # one full roll, ending upright
    t, x, ref = _run(np.zeros((n, 3)), np.zeros((n, 3)), att=att)
    reason, at = divergence(t, x, ref)
    assert reason == "roll-over"
    assert at == pytest.approx(t[np.argmax(att[:, 0] > math.pi / 2)])
    x2 = x.copy()
    x2[:10, 0] = np.nan                          # not recorded: left out, not judged
    assert divergence(t, x2, ref) == ("roll-over", at)
    x2[-1, :3] = 10.0                            # the plant gave up here, rolled over before
    assert divergence(t, x2, ref, failed=True) == ("roll-over", at)
    att[:, 0] = 0.0
    att[:, 1] = 0.4                              # tilted, not over
    t, x, ref = _run(np.zeros((n, 3)), np.zeros((n, 3)), att=att)
    assert divergence(t, x, ref) == (None, None)
    assert divergence(t, x, ref, failed=True) == ("numerical", pytest.approx(t[-1]))


def test_metrics_of_a_log_peak_and_keys():
    t, x, ref = _step_response(1.0, 1.0)
    x[200, 5] = 2 * math.pi + 0.004     # a full yaw turn plus 4 mrad
    log = RunLog(t, x, ref, np.zeros((len(t) - 1, 6)), np.zeros(0))
    m = metrics(log)
    keys = ("x_mm", "y_mm", "z_mm", "phi_mrad", "theta_mrad", "psi_mrad")
    for k in ("rmse", "final_error", "peak_error"):
        assert tuple(m[k]) == keys
    assert m["peak_error"]["x_mm"] == pytest.approx(1000.0)
    assert m["peak_error"]["psi_mrad"] == pytest.approx(4.0)
    assert not m["diverged"] and m["divergence_reason"] is None
    assert set(m["peak_attitude"]) == {"roll_rad", "pitch_rad", "tilt_rad"}


class _Runaway:
    """A controller stub whose wrench (1e38 N, finite in float32) the plant cannot survive."""

    qp_failures = 0

    class info:  # noqa: N801  (the StepInfo fields run_closed_loop reads)
        step_us, fallback, saturated = 0.0, False, False

    def reset(self) -> None:
        pass

    def step(self, t, eta, nu, ref):
        return np.array([1e38, 0, 0, 0, 0, 0])


def test_a_plant_failure_in_the_loop_is_reported_not_raised(naminow):
    from auv_hil.model.scenario import load_scenario
    sc = load_scenario("no-current")
    log = run_closed_loop(sc, naminow, _Runaway())
    assert log.failure is not None and "non-finite" in log.failure
    assert len(log.t) == len(log.x) < sc.n_control + 1 and len(log.tau) == len(log.t) - 1
    m = metrics(log)
    assert m["diverged"] and m["divergence_reason"] == "numerical"
