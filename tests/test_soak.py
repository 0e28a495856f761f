"""Short soak: 8 vehicle/controller pairs as clients of one Zenoh router, the router killed and
restarted mid-run (the 5-minute version, without the restart and with 0 commands lost, runs under
make bench)."""

from __future__ import annotations

import pytest

from auv_hil.harness.soak import memory_growth, run_soak


@pytest.mark.slow
def test_eight_pairs_survive_a_router_restart():
    r = run_soak(pairs=8, duration=20.0, router_restart_at=8.0)
    assert len(r["per_pair"]) == 8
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
