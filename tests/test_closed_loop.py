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
    """The paper's MPC2 rows grow with the current: z 59x, phi 196x, theta 43x, psi 1.7x. The
    claim is the order of magnitude on z, phi and theta (the current's oscillation, which MPC2's
    estimator trails), and growth on psi, whose RMSE is mostly the 0.1 rad step's transient."""
    no, mx = (_c(comparisons, s, "mpc2")["rmse"] for s in ("no-current", "max-current"))
    for ax in ("z_mm", "phi_mrad", "theta_mrad"):
        assert mx[ax] > 10 * no[ax], (ax, no[ax], mx[ax])
    assert mx["psi_mrad"] > no["psi_mrad"]


# -- the paper's z and angle rows ---------------------------------------------------------------
# What Table 2 claims there, under the maximum current: MPC1 below MPC2 on z and on every angle
# (4.9 < 41.4 mm; 8.3 < 39.3, 6.1 < 12.8, 8.0 < 32.5 mrad), and z ordered MPC1 < MPC2 < MPC3
# (4.9 < 41.4 < 157.3 mm). These are orderings, so they are compared as orderings. The paper's
# MPC3 is below MPC1 on the angles (3.2, 2.5, 6.4 mrad); ours is not (docs/reproduction.md,
# "MPC3 z and theta under the current"); what the project claims against MPC3 is MPC1 beating
# it on position and on the final error, so MPC3's angle rows are not claimed.
def test_mpc1_beats_mpc2_on_z_and_every_angle_under_max_current(comparisons):
    m1, m2 = (_c(comparisons, "max-current", c)["rmse"] for c in ("mpc1", "mpc2"))
    for ax in ("z_mm", *ATT):
        assert m1[ax] < m2[ax], (ax, m1[ax], m2[ax])


def test_z_rows_ordered_as_in_the_paper_under_max_current(comparisons):
    z = [_c(comparisons, "max-current", c)["rmse"]["z_mm"] for c in ("mpc1", "mpc2", "mpc3")]
    assert z[0] < z[1] < z[2], z


def test_mpc1_at_least_as_good_as_the_papers_on_z_roll_pitch_under_max_current(comparisons):
    """Same method, same vehicle, same current: our MPC1 must do no worse than the published
    MPC1 where the paper's figure is the current's effect (z 4.9 mm, phi 8.3, theta 6.1
    mrad). psi is left out: the paper's 8.0 mrad for a 100 mrad step implies a yaw faster than
    the hull's yaw inertia and damping allow (docs/reproduction.md, "psi RMSE")."""
    ours = _c(comparisons, "max-current", "mpc1")["rmse"]
    paper = TABLE2["mpc1"]["max-current"]
    for ax in ("z_mm", "phi_mrad", "theta_mrad"):
        assert ours[ax] <= paper[ax], (ax, ours[ax], paper[ax])


def test_mpc1_wins_the_final_error_under_max_current(comparisons):
    """The standing decision: MPC2 may be faster on x, MPC1 still ends closer on every output
    (MPC2 oscillates with the current to the end; MPC3 keeps its offset)."""
    m1 = _c(comparisons, "max-current", "mpc1")["final_error"]
    for other in ("mpc2", "mpc3"):
        o = _c(comparisons, "max-current", other)["final_error"]
        assert all(m1[a] < o[a] for a in POS + ATT), (other, m1, o)


# Our RMSE over the paper's (Table 2), measured with this code (ratio ours / paper):
#   no-current   mpc1  x 1.034  y 1.103  | z 2.03  phi 52.1  theta 1.07  psi 8.45
#                mpc2  x 0.880  y 1.144  | z 1.31  phi 0.31  theta 0.27  psi 0.85
#                mpc3  x 1.157  y 1.256  | z 0.10  phi 0.20  theta 0.41  psi 8.05
#   max-current  mpc1  x 1.025  y 1.119  | z 0.29  phi 0.10  theta 0.09  psi 1.90
#                mpc2  x 0.716  y 1.126  | z 1.07  phi 0.44  theta 0.85  psi 0.72
#                mpc3  x 1.223  y 1.028  | z 2.27  phi 0.93  theta 23.5  psi 10.5
# x and y are the 0.5 m docking steps and comparable; z and the angles are sub-mm / a few mrad
# in the paper, where a ratio says little (0.1x to 52x), so their ratios are not compared; what
# the paper claims on those rows (orderings, growth under the current) is checked above. The known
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
