"""The whole compass: heading targets and initial headings anywhere in (-pi, pi], across the
seam at +-pi the short way, for every controller (``base.Controller._continuous``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_hil.controllers import make_controller
from auv_hil.model.current import Current
from auv_hil.model.scenario import load_scenario
from auv_hil.offline.closed_loop import run_closed_loop
from auv_hil.offline.metrics import metrics


def _seam(start: float, goal: float, duration: float = 40.0):
    base = load_scenario("max-current")
    return base.with_(name="seam", duration_s=duration,
                      eta0=np.array([0, 0, 0, 0, 0, start]),
                      ref_times=np.array([0.0]), ref_etas=np.array([[0, 0, 0, 0, 0, goal]]),
                      current=Current("paper", 0.3, math.pi / 10, 0.0))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mpc1", "mpc1-robust", "mpc2", "mpc3"])
def test_a_turn_across_the_seam_goes_the_short_way_and_docks(naminow, name):
    """Facing 3.0 rad, asked for -3.0 rad (0.28 rad the short way) under a 0.3 m/s current:
    before the seam was handled the paper's MPC1 rolled over and MPC2 ran away. Each ends
    on the heading within the error its own docking gives (MPC3 keeps its steady offset in
    position, not in yaw), never turning the long way (|psi error| stays below the 0.28 rad
    it started with, plus a margin for the current's push)."""
    sc = _seam(3.0, -3.0)
    log = run_closed_loop(sc, naminow, make_controller(name, naminow, sc.Ts))
    m = metrics(log)
    assert not m["diverged"], m["divergence_reason"]
    assert m["final_error"]["psi_mrad"] < 15.0
    assert m["peak_error"]["psi_mrad"] < 400.0          # the short way: 283 mrad to go
    assert m["peak_attitude"]["roll_rad"] < 0.05


def test_the_seam_changes_nothing_away_from_it(naminow):
    """Angles that need no turn pass through bit for bit: the paper's run is unchanged."""
    ctrl = make_controller("mpc1", naminow, 0.1)
    eta = np.array([1.0, 2.0, 3.0, 0.1, -0.2, 3.1])
    ref = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -3.1])
    e1, r1 = ctrl._continuous(eta, ref)
    assert e1 is eta and r1[5] == pytest.approx(-3.1 + 2 * math.pi)
    e2, _ = ctrl._continuous(np.array([1.0, 2.0, 3.0, 0.1, -0.2, -3.1]), ref)
    assert e2[5] == pytest.approx(-3.1 + 2 * math.pi)   # through the seam: continuous
    ctrl.reset()
    e3, _ = ctrl._continuous(np.array([0, 0, 0, 0, 0, -3.1]), ref)
    assert e3[5] == -3.1                                # a reset forgets the turn count
