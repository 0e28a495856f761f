"""Live, as an operator does it: a pymavlink station streams a drifting dock to the real-time
services (``auv_hil.harness.stream``), and the vehicle follows it."""

from __future__ import annotations

import pytest

from auv_hil.harness.stream import run_stream


@pytest.mark.slow
def test_a_dock_streamed_at_10_hz_is_followed_and_a_nan_target_refused(tmp_path):
    """Positions only at 10 Hz, the dock drifting 0.22 m/s for 9 s, then one target with a NaN:

    * after 6 s of following the RMS error is within the tracking campaign's goal from
      positions (10 mm), and the vehicle docks on the held target (5 mm) -- the NaN target
      refused, counted as ``non_finite``, and the target in force kept;
    * it is on average neither ahead of the dock nor behind it by 0.4 mm: each target is timed
      from when it arrived, not when the bridge's loop read it (read times put it 0.6 mm
      behind, the dock at 0.22 m/s);
    * every other target is taken, no control period missed, no failsafe;
    * the bridge reports the target in force on every change, not only at 1 Hz: a changing
      10 Hz stream is echoed at nearly its rate (a 1 Hz report would give one in ten);
    * the bridge speaks as system 254 to the station."""
    r = run_stream(10.0, move_s=9.0, follow_from_s=6.0, settle_s=4.0, workdir=tmp_path,
                   nan_after=True)
    print(r)
    assert r["rms_pos_mm"] < 10.0 and abs(r["along_mm"]) < 0.4
    assert r["still_pos_mm"] < 5.0 and r["peak_tilt_rad"] < 0.1
    assert r["refused_by_reason"] == {"non_finite": 1}
    assert r["targets_accepted"] >= r["targets_sent"] - 2
    assert r["deadline_misses"] == 0 and r["failsafe_events"] == 0
    assert r["target_reports"] >= 0.5 * r["targets_sent"]
    assert r["bridge_sysid"] == 254
