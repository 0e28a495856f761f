"""Short fuzz runs against a running plant and a running bridge (the long run: make fuzz)."""

from __future__ import annotations

import json

import pytest

from auv_hil.harness.fuzz import fuzz_bridge, fuzz_plant


@pytest.mark.slow
def test_fuzz_command_plant_keeps_running_and_counts_bridge_never_publishes_nonfinite(
        tmp_path, capsys):
    """``auv-hil fuzz``: 3000 cases at a plant (seed 11), then 3000 at a bridge (seed 12)."""
    from auv_hil.cli import main
    from auv_hil.harness import fuzz
    from auv_hil.link.wire import dialect as d
    from auv_hil.link.wire.codec import Codec
    cases, seed = 3000, 11
    rep = tmp_path / "fuzz.json"
    assert main(["fuzz", "--cases", str(cases), "--seed", str(seed), "--json", str(rep)]) == 0
    out = capsys.readouterr().out
    assert f"plant : {cases} cases" in out and f"bridge: {cases} cases" in out
    report = json.loads(rep.read_text())
    r = report["plant"]
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0
    assert s["frames_malformed"] > 500                  # random, truncated, flipped, CRC, ids
    assert s["cmds_rejected_invalid"] > 300             # NaN/inf, beyond limits, wrong target
    assert s["cmds_wrong_target"] > 50
    kinds = s["frames_malformed_by_kind"]
    assert kinds["unknown_id"] > 50 and kinds["bad_crc"] > 50 and kinds["truncated"] > 50
    assert sum(kinds.values()) == s["frames_malformed"]
    assert r["applied_finite"] and r["applied_max_abs"] <= 2000.0
    # seeded: the same mutator draws the same cases, kind by kind ...
    mut = fuzz.Mutator(seed, fuzz._wrench_factory(Codec(254, d.MAV_COMP_ID_ONBOARD_COMPUTER)))
    for _ in range(cases):
        mut.case()
    n = mut.counts
    assert r["cases"] == n and sum(n.values()) == cases
    # ... and each datagram of these kinds is one frame the plant must refuse for it
    assert kinds["bad_crc"] >= n["crc"] and s["cmds_wrong_target"] >= n["target"]
    assert s["cmds_rejected_invalid"] >= n["nonfinite"] + n["range"] + n["target"]

    r = report["bridge"]
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0 and sum(r["cases"].values()) == cases
    assert s["frames_malformed"] > 500
    assert s["state_rejected_invalid"] > 100            # NaN/inf and absurd states
    assert r["wrenches_seen"] > 100 and r["wrenches_nonfinite"] == 0


@pytest.mark.slow
def test_fuzzed_ardusub_plant_refuses_bad_manual_control(tmp_path):
    r = fuzz_plant(3000, seed=13, workdir=tmp_path, profile="ardusub")
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0
    assert s["frames_malformed"] > 500
    assert s["cmds_rejected_invalid"] > 300             # axes out of range, wrong target
    assert s["cmds_wrong_target"] > 50
    assert s["cmds_accepted"] > 100
    # what was applied stayed within the MANUAL_CONTROL scale (800 N, 300 N m)
    assert r["applied_finite"] and r["applied_max_abs"] <= 800.0


@pytest.mark.slow
def test_fuzzed_ardusub_bridge_sends_only_valid_manual_control(tmp_path):
    r = fuzz_bridge(3000, seed=14, workdir=tmp_path, autopilot="ardusub")
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0
    assert s["frames_malformed"] > 500
    assert s["state_rejected_invalid"] > 100            # NaN/inf halves and absurd positions
    assert r["wrenches_seen"] > 100 and r["wrenches_nonfinite"] == 0
