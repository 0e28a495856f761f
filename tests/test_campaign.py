"""Campaigns: schema of the report, local and Dask execution, the docking envelope (seeded
sample, table, divergence map), and the robust MPC1 at a realistic INS with model mismatch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.offline import envelope as env
from auv_hil.offline.campaign import (
    Case,
    campaign,
    case_scenario,
    noise_margin,
    parse_vary,
    run_case,
)


def _check_schema(rep: dict, n_runs: int) -> None:
    assert {"scenario", "scenarios", "controllers", "seeds", "vary", "runs",
            "diverged_if"} <= set(rep)
    assert ("summary" in rep) != ("envelope" in rep and not rep["vary"])
    assert len(rep["runs"]) == n_runs
    for r in rep["runs"]:
        assert {"scenario", "controller", "params", "seed", "rmse", "final_error",
                "peak_error", "peak_attitude", "settle_s", "diverged", "divergence_reason",
                "qp_failures", "saturated_s"} <= set(r)
        assert r["diverged"] == (r["divergence_reason"] is not None)
    for s in rep.get("summary", []):
        assert {"controller", "params", "n", "divergence_rate", "rmse", "final_error"} <= set(s)
        assert set(s["rmse"]["x_mm"]) == {"median", "p95"}


@pytest.mark.slow
def test_small_campaign_schema_and_plot(tmp_path):
    from auv_hil.cli import main
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["campaign", "--scenario", "max-current", "--controllers", "mpc1,mpc3",
                 "--seeds", "2", "--vary", "noise=1:3:2", "--workers", "2", "--json", str(out),
                 "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    _check_schema(rep, 2 * 2 * 2)
    assert rep["vary"] == {"noise": [1.0, 3.0]}
    assert set(rep["noise_margin"]) == {"mpc1", "mpc3"}
    assert png.stat().st_size > 10_000
    # seeded: the same case gives the same result
    r = run_case(Case("max-current", "mpc1", (("noise", 1.0),), 1))
    same = [x for x in rep["runs"] if x["controller"] == "mpc1" and x["seed"] == r["seed"]
            and x["params"] == {"noise": 1.0}][0]
    assert same["rmse"] == r["rmse"]


@pytest.mark.slow
def test_campaign_on_dask_local_cluster():
    from dask.distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        rep = campaign("no-current", ["mpc2"], 2, [("V_c", [0.0, 0.1])],
                       dask_scheduler=cluster.scheduler_address)
    _check_schema(rep, 4)
    assert all(not r["diverged"] for r in rep["runs"])


def test_divergence_is_counted_not_raised():
    # the paper's MPC1 does not survive a realistic INS on every seed (README 'Robustness');
    # seed index 1 rolls it over: that run is reported as diverged, not raised
    r = run_case(Case("max-current-realistic-ins", "mpc1", (), 1))
    assert r["diverged"]
    s = noise_margin([{"controller": "a", "params": {"noise": n}, "divergence_rate": d}
                      for n, d in ((0.5, 0.0), (1.0, 0.0), (2.0, 0.5), (4.0, 0.0))])
    assert s == {"a": 1.0}


def test_vary_parsing():
    assert parse_vary("V_c=0:0.4:3") == ("V_c", [0.0, 0.2, 0.4])
    assert parse_vary("ref_z=-1:1:3") == ("ref_z", [-1.0, 0.0, 1.0])
    assert parse_vary("ref_psi=0:1:2") == ("ref_psi", [0.0, 1.0])
    assert parse_vary("noise=0.1:10:3:log") == ("noise", pytest.approx([0.1, 1.0, 10.0]))
    for bad in ("V_c", "colour=0:1:2", "noise=0:1:0", "noise=a:b:c", "noise=0:1:3:log",
                "noise=1:2:3:lin"):
        with pytest.raises(ConfigError):
            parse_vary(bad)


# the fast tier keeps the nominal model; the mismatched ones are 9 more closed-loop runs
@pytest.mark.parametrize("mismatch", [
    (), pytest.param((("added_mass", 0.8), ("damping", 1.2)), marks=pytest.mark.slow),
    pytest.param((("added_mass", 1.2), ("damping", 0.8)), marks=pytest.mark.slow),
    pytest.param((("mismatch", 0.2),), marks=pytest.mark.slow)])
def test_mpc1_robust_docks_with_realistic_ins(mismatch):
    for seed in range(3):
        r = run_case(Case("max-current-realistic-ins", "mpc1-robust", mismatch, seed))
        fe = r["final_error"]
        assert not r["diverged"] and r["qp_failures"] == 0
        assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 10.0, (mismatch, seed, fe)
        assert max(fe["phi_mrad"], fe["theta_mrad"], fe["psi_mrad"]) < 10.0, (mismatch, fe)
        assert np.isfinite(r["rmse"]["x_mm"])


def test_a_case_sets_target_current_and_length():
    sc = case_scenario(Case("no-current", "mpc1", (("ref_z", 0.7), ("ref_psi", -0.4),
                                                    ("V_c", 0.3)), 2, 12.0))
    assert sc.ref_etas[-1].tolist() == [0.5, 0.5, 0.7, 0.0, 0.0, -0.4]
    assert sc.current.kind == "paper" and sc.current.V_c == 0.3 and sc.current.d_c == 0.0
    assert sc.duration_s == 12.0 and sc.seed == 1 + 2


@pytest.mark.parametrize("sampler", env.SAMPLERS)
def test_envelope_sample_is_seeded_and_inside_the_bounds(sampler):
    a = env.sample(64, seed=3, sampler=sampler)
    assert a == env.sample(64, seed=3, sampler=sampler)
    assert a != env.sample(64, seed=4, sampler=sampler)
    for k, (lo, hi) in env.BOUNDS.items():
        v = np.array([p[k] for p in a])
        assert lo <= v.min() and v.max() <= hi
        # space-filling: every quarter of each range holds points
        assert len(np.unique(np.floor(4 * (v - lo) / (hi - lo)).clip(0, 3))) == 4, k
    with pytest.raises(ConfigError):
        env.sample(0)
    with pytest.raises(ConfigError):
        env.sample(4, sampler="grid")


@pytest.mark.slow   # a campaign of 8 runs of 20 s (conftest: campaigns are slow)
def test_envelope_campaign_at_both_ins_levels(tmp_path, capsys):
    from auv_hil.cli import main
    out, png = tmp_path / "e.json", tmp_path / "e.png"
    assert main(["campaign", "--scenario", "max-current,max-current-realistic-ins",
                 "--controllers", "mpc1,mpc3", "--envelope", "2", "--duration", "20",
                 "--workers", "1", "--json", str(out), "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    _check_schema(rep, 2 * 2 * 2)
    assert rep["envelope"]["n"] == 2 and rep["envelope"]["sampler"] == "sobol"
    pts = env.sample(2, 0)
    for r in rep["runs"]:
        assert r["duration_s"] == 20.0
        assert r["params"] == pts[r["seed"] - 1]   # point j, INS seed offset j
    rows = {(s["scenario"], s["controller"]): s for s in rep["envelope_summary"]}
    assert set(rows) == {(sc, c) for sc in ("max-current", "max-current-realistic-ins")
                         for c in ("mpc1", "mpc3")}
    for s in rows.values():
        assert s["n"] == 2 and sum(s["outcomes"].values()) == 2
        for k in ("final_pos_mm", "final_att_mrad", "peak_roll_rad", "peak_pitch_rad",
                  "settle_s"):
            assert set(s[k]) == {"median", "p95", "max"}
    printed = capsys.readouterr().out
    assert printed.count("| max-current") == 4 and "diverged (roll-over" in printed
    assert png.stat().st_size > 10_000


def test_envelope_statistics_count_never_as_never():
    s = env._stats([1.0, 2.0, None])
    assert s["median"] == 2.0 and s["p95"] is None and s["max"] is None
    assert env._stats([1.0, 3.0]) == {"median": 2.0, "p95": pytest.approx(2.9), "max": 3.0}
