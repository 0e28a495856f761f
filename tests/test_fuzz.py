"""Short fuzz runs against a running plant and a running bridge (the long run: make fuzz)."""

from __future__ import annotations

import pytest

from auv_hil.harness.fuzz import fuzz_bridge, fuzz_plant


@pytest.mark.slow
def test_fuzzed_plant_keeps_running_and_counts(tmp_path):
    r = fuzz_plant(3000, seed=11, workdir=tmp_path)
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0
    assert s["frames_malformed"] > 500                  # random, truncated, flipped, CRC, ids
    assert s["cmds_rejected_invalid"] > 300             # NaN/inf, beyond limits, wrong target
    assert s["cmds_wrong_target"] > 50
    kinds = s["frames_malformed_by_kind"]
    assert kinds["unknown_id"] > 50 and kinds["bad_crc"] > 50 and kinds["truncated"] > 50
    assert sum(kinds.values()) == s["frames_malformed"]
    assert r["applied_finite"] and r["applied_max_abs"] <= 2000.0


@pytest.mark.slow
def test_fuzzed_bridge_keeps_running_never_publishes_nonfinite(tmp_path):
    r = fuzz_bridge(3000, seed=12, workdir=tmp_path)
    s = r["stats"]
    assert r["alive_during"] and r["exit_code"] == 0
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
