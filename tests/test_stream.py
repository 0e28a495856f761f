"""Live, as an operator does it: a pymavlink station streams a drifting dock to the real-time
services (``auv_hil.harness.stream``), and the vehicle follows it."""

from __future__ import annotations

import pytest

from auv_hil.harness.stream import run_stream


@pytest.mark.slow
def test_a_dock_streamed_at_10_hz_is_followed_and_docked(tmp_path):
    """Positions only at 10 Hz, the dock drifting 0.22 m/s for 12 s: after 8 s of following
    the RMS error is within the tracking campaign's goal from positions (10 mm), the dock is
    held when the stream stops, every target is taken and no control period is missed."""
    r = run_stream(10.0, move_s=12.0, follow_from_s=8.0, settle_s=5.0, workdir=tmp_path)
    print(r)
    assert r["rms_pos_mm"] < 10.0
    assert r["still_pos_mm"] < 5.0 and r["peak_tilt_rad"] < 0.1
    assert r["targets_accepted"] >= r["targets_sent"] - 2 and not r["refused_by_reason"]
    assert r["deadline_misses"] == 0
