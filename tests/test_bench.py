"""``auv-hil bench`` beyond the QP recording (tests/test_controllers.py): its parts on a shortened
``max-current``, what it prints, and the command end to end without the networked runs. Timing
values are only checked to be measured (finite, positive): what they are is the bench's to say."""

from __future__ import annotations

import json
import math

import pytest

from auv_hil.harness import bench
from auv_hil.model.scenario import load_scenario

SHORT_S = 2.0    # 20 control steps: every controller past its warm-up, 20 recorded QPs


def _short(name: str = "max-current"):
    return load_scenario(name).with_(duration_s=SHORT_S)


def _measured(d: dict) -> bool:
    return all(math.isfinite(v) and v > 0 for v in d.values())


def test_qp_backends_agree_and_the_wrapper_cost_is_their_difference(naminow):
    q = bench.qp_backends(_short(), naminow)
    assert q["daqp"]["max_rel_err_vs_daqp"] == 0.0       # DAQP is the reference
    # OSQP is set up to match an exact solve to about 1e-6 relative (controllers/qp.py);
    # 1e-4 is the bound tests/test_controllers.py holds it to on the same kind of sequence
    assert q["osqp"]["max_rel_err_vs_daqp"] <= 1e-4
    assert _measured(q["daqp"]["solve_us"]) and _measured(q["osqp"]["solve_us"])
    assert q["daqp_wrapper_us"] == pytest.approx(q["daqp"]["solve_us"]["median"]
                                                 - q["daqp_raw_us"])


def test_plant_step_measures_both_kernels(naminow):
    p = bench.plant_step(_short(), naminow)
    assert _measured(p["compiled_us"]) and p["reference_numpy_us"] > 0


def _report(naminow) -> dict:
    """A whole bench report: the cheap parts measured, the costly ones (controllers over a
    run, services, SITL, flood) as their shapes with made-up figures."""
    step = {"step_us": {"median": 150.0, "p99": 300.0}, "wall_s": 0.1}
    r = {n: dict(step) for n in ("mpc1", "mpc1-robust", "mpc2", "mpc3")}
    r["mpc1"] = step | {"breakdown_us": {k: {"median": 1.0, "p99": 2.0} for k in
                                         ("model_us", "terminal_us", "prediction_us", "qp_us")},
                        "dare_fallbacks": 0}
    r["qp"] = bench.qp_backends(_short(), naminow)
    r["plant"] = bench.plant_step(_short(), naminow)
    r["service"] = {s: {"service": s, "controller": "mpc1-robust" if s == "bridge" else None,
                        "import_s": 1.0, "ready_s": 2.0, "rss_mb": 200.0, "peak_rss_mb": 210.0,
                        "modules": ["numba"]} for s in ("bridge", "plant")}
    lat = {"median": 0.5, "p99": 1.5}
    r["sitl"] = {m: {"busy_poll_us": us, "realtime_latency_ms": lat,
                     "realtime_applied_latency_ms": lat,
                     **{tr: {"real_time_factor": 40.0, "wall_s": 0.8, "ratio_to_inprocess": 8.0}
                        for tr in ("udp", "zenoh")}}
                 for m, us in (("sleep", 0.0), ("busy_poll", bench.BUSY_POLL_US))}
    r["flood"] = {n: {"rate_each": 20000.0, "final_pos_error_mm": 1.0, "real_time_factor": 1.0,
                      "failsafe_events": 0, "state_timeouts": 0, "plant_refused_peak_per_s": 9e3}
                  for n in ("unsigned", "signed")}
    return r


def test_report_prints_every_part(naminow, capsys):
    bench.print_report(_report(naminow))
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| mpc")]
    assert [ln.split(" | ")[0] for ln in rows] == ["| mpc1", "| mpc1-robust", "| mpc2", "| mpc3"]
    for part in ("| model |", "| qp |", "| daqp |", "| osqp |", "plant physics step",
                 "DAQP wrapper's own cost", "bridge (mpc1-robust), UDP", "plant, UDP",
                 "[sleep] lockstep SITL over udp", "[busy_poll] lockstep SITL over zenoh",
                 "[sleep] real-time loopback latency", "flood 20000/s to each service, signed"):
        assert part in out, part


@pytest.mark.slow
def test_bench_command_writes_what_it_prints(monkeypatch, tmp_path, capsys, naminow):
    """``auv-hil bench --no-sitl --no-flood`` on the shortened scenario; the services' start-up
    (three starts of each in a fresh interpreter) replaced by a stub, the rest measured."""
    from auv_hil.cli import main
    monkeypatch.setattr(bench, "load_scenario", _short)
    started = []
    monkeypatch.setattr(bench, "service_weight",
                        lambda s: started.append(s) or _report(naminow)["service"][s])
    out = tmp_path / "bench.json"
    assert main(["bench", "--no-sitl", "--no-flood", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert started == ["bridge", "plant"] and "sitl" not in r and "flood" not in r
    for name in ("mpc1", "mpc1-robust", "mpc2", "mpc3"):
        assert _measured(r[name]["step_us"]) and r[name]["wall_s"] > 0
    # MPC1 broken down: every part measured on every step but the first
    assert set(r["mpc1"]["breakdown_us"]) == {"model_us", "terminal_us", "prediction_us",
                                             "qp_us"}
    assert all(_measured(v) for v in r["mpc1"]["breakdown_us"].values())
    assert "breakdown_us" not in r["mpc2"]
    printed = capsys.readouterr().out
    assert f"| mpc1 | {r['mpc1']['step_us']['median']:.0f} |" in printed
    assert "lockstep SITL" not in printed


@pytest.mark.slow
def test_service_weight_script_starts_a_service_that_loads_only_what_it_runs():
    """The bench's start-up probe, once (the bench takes the median of three), for the bridge:
    it builds the service from its config as the command line does, so a config change that
    breaks it fails here. Plotting and the campaign's cluster are offline tools: a service that
    loads them pays their import and memory for nothing."""
    import subprocess
    import sys

    from auv_hil.harness.procs import service_env
    out = subprocess.run([sys.executable, "-c", bench._WEIGHT, "bridge", "mpc1-robust"],
                         env=service_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    w = json.loads(out.stdout)
    assert 0 < w["import_s"] < w["ready_s"] and 0 < w["rss_mb"] <= w["peak_rss_mb"]
    assert "numba" in w["modules"]                      # compiled kernels by default
    assert not {"matplotlib", "dask"} & set(w["modules"]), w["modules"]
