"""Short soak: 8 vehicle/controller pairs as clients of one Zenoh router, the router killed and
restarted mid-run (the 5-minute version, without the restart and with 0 commands lost, runs under
make bench)."""

from __future__ import annotations

import pytest

from auv_hil.harness.soak import memory_growth, run_soak


@pytest.mark.slow
def test_three_pairs_survive_a_router_restart():
    r = run_soak(pairs=3, duration=20.0, router_restart_at=8.0)
    assert len(r["per_pair"]) == 3
    for p in r["per_pair"]:
        assert p["plant_exit"] == 0
        # the router's death is injected loss: what a bridge sends before its state timeout
        # (0.5 s = 5 periods) and the one frame in flight may be lost, nothing more
        assert p["cmds_lost"] <= 6, p
        assert p["cmds_received"] > 100               # 10 Hz control for most of the 20 s
        assert 1 <= p["failsafe_events"] <= 2, p      # the router outage, and nothing else
        assert all(f["exit_s"] is not None for f in p["failsafe_periods"])  # control resumed
        assert p["latency_ms"]["median"] < 20.0
    assert memory_growth(r) < 0.10
    assert r["bridges_hung_on_exit"] == 0   # every bridge left promptly on SIGTERM


# -- the verdicts on a soak report, on crafted reports (no process started) ---------------------
def _pair(**over) -> dict:
    p = {"sysid": 1, "plant_exit": 0, "cmds_sent": 100, "cmds_received": 100, "cmds_lost": 0,
         "latency_ms": {"median": 1.0, "p99": 2.0}, "deadline_misses": 0, "failsafe_events": 0,
         "failsafe_periods": [], "rss_kib": {"plant": [1000, 1010], "bridge": [2000, 2000]}}
    return p | over


def _report(pairs, cpu=0.3, router=0.1, mem=4000.0) -> dict:
    return {"per_pair": pairs, "load": {"cpus": 2, "services_cpu_share": cpu,
                                        "router_core_share": router, "services_rss_mib": 100.0,
                                        "mem_available_min_mib": mem}}


@pytest.mark.parametrize("fault", [{"deadline_misses": 1}, {"cmds_lost": 1},
                                   {"failsafe_events": 1}, {"plant_exit": 1}])
def test_one_fault_in_one_pair_is_not_healthy(fault):
    from auv_hil.harness.soak import healthy
    assert healthy(_report([_pair(), _pair(sysid=2)]))
    assert not healthy(_report([_pair(), _pair(sysid=2, **fault)]))


@pytest.mark.parametrize("load, factor", [
    ({"mem": 100.0, "router": 0.9, "cpu": 0.9}, "memory"),    # memory first: it kills processes
    ({"router": 0.85, "cpu": 0.9}, "router"),                  # a router near a core of its own
    ({"cpu": 0.95}, "cpu"),
    ({}, "none measured")])
def test_limiting_factor_names_what_ran_out(load, factor):
    from auv_hil.harness.soak import limiting_factor
    assert limiting_factor(_report([_pair()], **load)).startswith(factor)


def test_memory_growth_is_the_largest_relative_rss_growth():
    r = _report([_pair(), _pair(rss_kib={"plant": [1000, 1250], "bridge": [None, 5000]})])
    assert memory_growth(r) == pytest.approx(0.25)   # a service gone at a probe is skipped


def _fake_soaks(monkeypatch, first_bad: int, error: bool = False) -> list[int]:
    """run_soak replaced: fleets below ``first_bad`` pairs are healthy; at it, one pair loses
    commands with the CPUs saturated (or the start fails, with ``error``)."""
    from auv_hil.errors import ServiceError
    from auv_hil.harness import soak
    calls = []

    def fake(pairs, duration, router_restart_at=None, progress=False):
        calls.append(pairs)
        if pairs >= first_bad and error:
            raise ServiceError("soak: not every pair started")
        bad = pairs >= first_bad
        return _report([_pair(sysid=i + 1, cmds_lost=int(bad and i == 0)) for i in range(pairs)],
                       cpu=0.97 if bad else 0.5)

    monkeypatch.setattr(soak, "run_soak", fake)
    return calls


def test_find_max_pairs_ramps_until_the_first_unhealthy_fleet(monkeypatch):
    from auv_hil.harness.soak import find_max_pairs
    calls = _fake_soaks(monkeypatch, first_bad=6)
    m = find_max_pairs(duration=5.0, start=2, step=2)
    assert calls == [2, 4, 6]                                   # and no further
    assert m["max_healthy_pairs"] == 4 and m["limited_by"] == "cpu"
    assert [r["healthy"] for r in m["runs"]] == [True, True, False]
    assert m["runs"][-1]["cmds_lost"] == 1 and m["runs"][-1]["limit"] == "cpu"


def test_find_max_pairs_stops_on_a_fleet_that_does_not_start(monkeypatch):
    from auv_hil.harness.soak import find_max_pairs
    calls = _fake_soaks(monkeypatch, first_bad=4, error=True)
    m = find_max_pairs(duration=5.0, start=2, step=2)
    assert calls == [2, 4] and m["max_healthy_pairs"] == 2
    assert m["limited_by"] == "soak: not every pair started"


def test_find_max_pairs_stops_at_its_limit(monkeypatch):
    from auv_hil.harness.soak import find_max_pairs
    calls = _fake_soaks(monkeypatch, first_bad=1000)
    assert find_max_pairs(duration=5.0, start=2, step=3, limit=9)["max_healthy_pairs"] == 8
    assert calls == [2, 5, 8]


def test_soak_command_prints_the_ramp_and_writes_its_json(monkeypatch, tmp_path, capsys):
    """``auv-hil soak --find-max`` and ``auv-hil soak`` on the fake soak: the table has a row
    per run, the verdict and the JSON are the harness's."""
    import json

    from auv_hil.cli import main
    _fake_soaks(monkeypatch, first_bad=4)
    out = tmp_path / "max.json"
    assert main(["soak", "--find-max", "--duration", "5", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| 2 | yes |" in printed and "| 4 | no | 0 | 1 | 0 | 97% |" in printed
    assert "largest healthy fleet: 2 pairs; first limit: cpu" in printed
    assert json.loads(out.read_text())["max_healthy_pairs"] == 2
    assert main(["soak", "--pairs", "3", "--duration", "5"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ")]
    assert len(rows) == 1 + 3                                   # the header and a row per pair
