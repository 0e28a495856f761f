"""A lockstep run whose controller sends wrenches the vehicle refuses goes on (failsafe for those
frames) and ends, instead of re-sending the same state for ever."""

from __future__ import annotations

import pytest

from auv_hil.harness.sitl import SitlOptions, run_sitl

pytestmark = pytest.mark.slow


def test_refused_wrenches_do_not_stall_lockstep():
    # the paper's MPC1 loses stability with one physics step of delay (docs/robustness.md): its
    # wrench grows past the plant's limits, which the plant refuses
    r = run_sitl(SitlOptions(controller="mpc1", compute_delay_ms=10.0))
    ps = r["services"]["plant"]
    assert ps["frames"] == 300 and r["state_msgs"] >= 300
    assert ps["cmds_rejected_invalid"] > 0
    assert ps["cmds_accepted"] + ps["failsafe_events"] == 300
