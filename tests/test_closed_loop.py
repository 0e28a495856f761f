"""The paper's closed-loop claims (Table 2, sec. 4), checked on our comparison runs."""

from __future__ import annotations

import json

import pytest

from auv_hil.offline.paper import TABLE2

POS = ("x_mm", "y_mm", "z_mm")
ATT = ("phi_mrad", "theta_mrad", "psi_mrad")


def _c(comparisons, scenario, name):
    return comparisons[scenario][0]["controllers"][name]


def test_mpc1_insensitive_to_the_current(comparisons):
    for ax in ("x_mm", "y_mm"):
        assert (_c(comparisons, "max-current", "mpc1")["rmse"][ax]
                <= 1.25 * _c(comparisons, "no-current", "mpc1")["rmse"][ax])


def test_mpc1_offset_free_under_max_current(comparisons):
    fe = _c(comparisons, "max-current", "mpc1")["final_error"]
    assert all(fe[a] < 5.0 for a in POS), fe
    assert all(fe[a] < 5.0 for a in ATT), fe


def test_mpc1_beats_mpc3_and_mpc2_on_y_z_under_max_current(comparisons):
    m1 = _c(comparisons, "max-current", "mpc1")["rmse"]
    for other in ("mpc2", "mpc3"):
        o = _c(comparisons, "max-current", other)["rmse"]
        assert m1["y_mm"] < o["y_mm"] and m1["z_mm"] < o["z_mm"], (other, m1, o)
    assert m1["x_mm"] < _c(comparisons, "max-current", "mpc3")["rmse"]["x_mm"]


@pytest.mark.xfail(strict=True, reason="known deviation, README 'Table 2': with the paper-row "
                   "reading of Table 1, MPC2 reaches x faster than MPC1 (it overshoots and "
                   "oscillates in y, z, phi, theta instead)")
def test_mpc1_beats_mpc2_on_x_under_max_current(comparisons):
    assert (_c(comparisons, "max-current", "mpc1")["rmse"]["x_mm"]
            < _c(comparisons, "max-current", "mpc2")["rmse"]["x_mm"])


def test_mpc3_keeps_a_larger_steady_offset(comparisons):
    m1 = _c(comparisons, "max-current", "mpc1")["final_error"]
    m3 = _c(comparisons, "max-current", "mpc3")["final_error"]
    assert all(m3[a] > 10 * m1[a] for a in POS), (m1, m3)


def test_mpc2_degrades_under_current(comparisons):
    no, mx = (_c(comparisons, s, "mpc2")["rmse"] for s in ("no-current", "max-current"))
    assert mx["z_mm"] > 10 * no["z_mm"] and mx["phi_mrad"] > 10 * no["phi_mrad"]


# Our RMSE over the paper's (Table 2), measured with this code (ratio ours / paper):
#   no-current   mpc1  x 1.034  y 1.103  | z 2.03  phi 52.1  theta 1.07  psi 8.45
#                mpc2  x 0.880  y 1.144  | z 1.31  phi 0.31  theta 0.27  psi 0.85
#                mpc3  x 1.157  y 1.256  | z 0.10  phi 0.20  theta 0.41  psi 8.05
#   max-current  mpc1  x 1.025  y 1.119  | z 0.29  phi 0.10  theta 0.09  psi 1.90
#                mpc2  x 0.716  y 1.126  | z 1.07  phi 0.44  theta 0.85  psi 0.72
#                mpc3  x 1.223  y 1.028  | z 2.27  phi 0.93  theta 23.5  psi 10.5
# x and y are the 0.5 m docking steps and comparable; z and the angles are sub-mm / a few mrad
# in the paper, where a ratio says little (0.1x to 52x), so they are not compared. The known
# deviations (README 'Table 2'): MPC2 reaches x faster than MPC1 (ratio 0.72 under max current,
# see the xfail above); MPC3's y is +26 %, accepted within 30 %. The tolerances are the measured
# deviation plus about 5 points.
@pytest.mark.parametrize("name, tol", [("mpc2", {"x_mm": 0.17, "y_mm": 0.20}),    # -12.0 %, +14.4 %
                                       ("mpc1", {"x_mm": 0.08, "y_mm": 0.15})])   # +3.4 %, +10.3 %
def test_no_current_rmse_near_paper(comparisons, name, tol):
    ours = _c(comparisons, "no-current", name)["rmse"]
    paper = TABLE2[name]["no-current"]
    for ax in ("x_mm", "y_mm"):
        assert abs(ours[ax] / paper[ax] - 1) <= tol[ax], (ax, ours[ax], paper[ax])


def test_mpc3_no_current_rmse_near_paper(comparisons):
    ours = _c(comparisons, "no-current", "mpc3")["rmse"]
    paper = TABLE2["mpc3"]["no-current"]
    assert abs(ours["x_mm"] / paper["x_mm"] - 1) <= 0.20   # +15.7 %
    # y: 92.6 mm against 73.7 mm (+26 %), explained in README 'Table 2'; within 30 %
    assert abs(ours["y_mm"] / paper["y_mm"] - 1) <= 0.30


def test_mpc1_max_current_rmse_near_paper(comparisons):
    """The paper's point for MPC1: under the maximum current its x/y RMSE stays at the
    no-current level, and so does ours (+2.5 %, +11.9 %)."""
    ours = _c(comparisons, "max-current", "mpc1")["rmse"]
    paper = TABLE2["mpc1"]["max-current"]
    for ax, tol in (("x_mm", 0.08), ("y_mm", 0.17)):
        assert abs(ours[ax] / paper[ax] - 1) <= tol, (ax, ours[ax], paper[ax])


def test_no_qp_failures(comparisons):
    for sc in comparisons.values():
        for c in sc[0]["controllers"].values():
            assert c["qp_failures"] == 0


def test_compare_json_schema(tmp_path):
    from auv_hil.cli import main
    out = tmp_path / "r.json"
    png = tmp_path / "r.png"
    assert main(["compare", "--scenario", "no-current", "--controllers", "mpc1", "--json",
                 str(out), "--plot", str(png)]) == 0
    d = json.loads(out.read_text())
    assert set(d) == {"scenario", "vehicle", "Ts", "duration_s", "seed", "controllers"}
    c = d["controllers"]["mpc1"]
    assert {"rmse", "final_error", "peak_error", "step_us", "qp_failures", "wall_s",
            "diverged", "divergence_reason"} <= set(c)
    assert set(c["rmse"]) == set(POS + ATT) == set(c["final_error"]) == set(c["peak_error"])
    assert c["diverged"] is False and c["divergence_reason"] is None
    assert all(c["peak_error"][a] >= c["final_error"][a] for a in POS + ATT)
    assert set(c["step_us"]) == {"median", "p99"}
    assert png.stat().st_size > 10_000


def test_mpc1_docks_with_wrench_limits_in_the_qp(naminow):
    """+-300 N / +-100 N m as QP rows: the wrench saturates for a while and MPC1 still docks."""
    import numpy as np

    from auv_hil.controllers import make_controller
    from auv_hil.controllers.tuning import Limits
    from auv_hil.model.scenario import load_scenario
    from auv_hil.offline.closed_loop import metrics, run_closed_loop

    lim = (300.0, 300.0, 300.0, 100.0, 100.0, 100.0)
    ctrl = make_controller("mpc1", naminow, 0.1, limits=Limits(tau_max=lim))
    log = run_closed_loop(load_scenario("max-current"), naminow, ctrl)
    fe = metrics(log)["final_error"]
    assert np.all(np.abs(log.tau) <= np.array(lim) * (1 + 1e-6))
    assert log.saturated_steps > 0 and log.qp_failures == 0
    assert max(fe[a] for a in POS) < 5.0 and max(fe[a] for a in ATT) < 5.0


_FLIP = """
name = "flip"
vehicle = "naminow-d"
duration_s = 30.0
Ts = 0.1
physics_rate_hz = 100.0
origin_depth = 10.0     # m: deep water, as the paper's scenarios
seed = 1

[[reference]]
t = 0.0
eta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[[reference]]
t = 5.0
eta = [1.0, -0.5, 0.3, 0.0, 0.0, 0.3]

[current]
kind = "paper"
V_c = 0.3
beta_c = 0.3141592653589793   # pi/10
d_c = 0.1

[ins]
sigma = [1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]
"""


def test_compare_reports_a_flipped_hull_and_exits_0(tmp_path, capsys):
    """Issue #13: the paper's MPC1 rolls the hull over on this step (sway and heave together,
    the roll axis has no restoring moment): reported as diverged, with its reason, and the
    comparison finishes with the other controllers' results."""
    from auv_hil.cli import main
    sc, out = tmp_path / "flip.toml", tmp_path / "flip.json"
    sc.write_text(_FLIP)
    assert main(["compare", "--scenario", str(sc), "--controllers", "mpc1,mpc2", "--json",
                 str(out)]) == 0
    c = json.loads(out.read_text())["controllers"]
    m1 = c["mpc1"]
    assert m1["diverged"] is True and m1["divergence_reason"] == "roll-over"
    assert m1["peak_attitude"]["tilt_rad"] > 1.5708
    assert 5.0 < m1["diverged_at_s"] < 30.0
    assert all(0.0 <= v <= 3141.6 for v in (m1["peak_error"][a] for a in ATT))  # wrapped
    assert c["mpc2"]["diverged"] is False
    assert "roll-over at" in capsys.readouterr().out
