"""Campaigns: schema of the report, local and Dask execution, and the robust MPC1 at a realistic
INS with model mismatch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.offline.campaign import Case, campaign, noise_margin, parse_vary, run_case


def _check_schema(rep: dict, n_runs: int) -> None:
    assert {"scenario", "controllers", "seeds", "vary", "runs", "summary",
            "diverged_if"} <= set(rep)
    assert len(rep["runs"]) == n_runs
    for r in rep["runs"]:
        assert {"controller", "params", "seed", "rmse", "final_error", "diverged",
                "qp_failures", "saturated_s"} <= set(r)
    for s in rep["summary"]:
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
