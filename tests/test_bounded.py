"""Memory that stays flat (issue 18, item 11): what the services keep per sample is bounded.

The services used to append every latency and step time to lists, which grew by MB an hour.
These tests run many periods of each service's own loop code and check that no container the
service holds grows with the number of periods, while the statistics did take every sample.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from auv_hil.harness.procs import free_port
from auv_hil.link.wire import messages as msg
from auv_hil.service.histogram import DurationHistogram


def _sizes(obj, depth: int = 3, prefix: str = "") -> dict[str, int]:
    """The size of every container an object holds (and its attributes' objects hold, down to
    ``depth``): lists, deques, dicts and sets by length, arrays by size, histograms by their
    counters."""
    out: dict[str, int] = {}
    for name, v in vars(obj).items():
        key = prefix + name
        if isinstance(v, DurationHistogram):
            out[key] = v.footprint()
        elif isinstance(v, (list, deque, dict, set, bytearray)):
            out[key] = len(v)
        elif isinstance(v, np.ndarray):
            out[key] = v.size
        elif depth > 0 and hasattr(v, "__dict__") and type(v).__module__.split(".")[0] in (
                "auv_hil", "plant_sim", "bridge"):
            out.update(_sizes(v, depth - 1, key + "."))
    return out


def test_histogram_quantiles_match_the_samples_and_its_memory_is_fixed():
    rng = np.random.default_rng(3)
    a = rng.lognormal(np.log(5e-3), 0.7, 20_000)       # latencies around 5 ms
    h = DurationHistogram()
    before = h.footprint()
    for v in a:
        h.record(float(v))
    assert h.footprint() == before and len(h) == a.size
    for q in (0.5, 0.99):   # within HdrHistogram's 0.1 % (and one sample's rank)
        ref = np.percentile(a, 100 * q, method="inverted_cdf")
        assert h.quantile(q) == pytest.approx(ref, rel=2e-3)
    s = h.summary()
    assert s["max"] == pytest.approx(a.max() * 1e3, rel=1e-12)   # exact, not binned
    assert s["mean"] == pytest.approx(a.mean() * 1e3, rel=1e-9)
    assert s["count"] == a.size


def test_histogram_keeps_a_constant_exact_and_counts_what_it_clamps():
    h = DurationHistogram(highest_s=1.0)
    for _ in range(10):
        h.record(0.01)
    assert h.summary() == {"median": 10.0, "p99": 10.0, "max": 10.0, "mean": pytest.approx(10.0),
                           "count": 10}
    h.record(-0.5)
    h.record(7.0)
    h.record(float("nan"))
    assert h.clamped == 2 and h.nonfinite == 1 and len(h) == 12 and h.max_s == 1.0
    assert DurationHistogram().summary()["median"] is None


def _plant_after(frames: int, monkeypatch):
    """A lockstep plant run in-process for ``frames`` periods, a stand-in controller answering
    every state at once (zero wrench)."""
    from plant_sim.config import PlantConfig
    from plant_sim.link import Command, PlantLink
    from plant_sim.service import PlantService
    Ts = 0.1   # no-current's control period
    svc = PlantService(PlantConfig(scenario="no-current", listen=f"udp://127.0.0.1:{free_port()}",
                                   duration=frames * Ts, compute_delay_ms=20.0))
    assert svc.sc.Ts == Ts
    monkeypatch.setattr(PlantLink, "has_peer", property(lambda self: True))
    monkeypatch.setattr(svc.link, "poll", lambda timeout, sim_time=None: [
        Command(round(sim_time * 1e6), round(sim_time / Ts), np.zeros(6), 0)])
    try:
        svc.run_lockstep()
    finally:
        svc.link.close()
    return svc


def test_plant_holds_nothing_that_grows_with_the_periods(monkeypatch):
    short, long = _plant_after(200, monkeypatch), _plant_after(5000, monkeypatch)
    assert (short.frames_done, long.frames_done) == (200, 5000)
    assert (len(short.latencies), len(long.latencies)) == (200, 5000)   # every period sampled
    # and the statistic means what it did: the modelled compute delay, in ms
    lat = long.stats()["latency_ms"]
    assert lat["median"] == lat["max"] == pytest.approx(long.delay_steps * long.sc.dt * 1e3)
    assert long.delay_steps > 0
    grown = {k: (v, _sizes(long)[k]) for k, v in _sizes(short).items()
             if _sizes(long).get(k) != v}
    assert not grown, f"containers that grew with the run: {grown}"


def _bridge_after(steps: int):
    """A real-time bridge's controller step, with prediction, on ``steps`` states."""
    from bridge.config import BridgeConfig
    from bridge.service import BridgeService
    svc = BridgeService(BridgeConfig(controller="mpc1", scenario="no-current", clock="realtime",
                                     predict="on", connect=f"udp://127.0.0.1:{free_port()}"))
    Ts_us = round(svc.sc.Ts * 1e6)
    eta, nu = svc.sc.eta0.copy(), svc.sc.nu0.copy()
    try:
        for k in range(steps):
            st = msg.State(k * Ts_us, eta, nu, 0)
            assert svc._accept(st) == "new"
            svc._compute(st, delay=0.02)
    finally:
        svc.ep.close()
    return svc


def test_bridge_holds_nothing_that_grows_with_the_steps():
    short, long = _bridge_after(100), _bridge_after(800)
    assert (len(short.step_s), len(long.step_s)) == (100, 800)
    assert len(long.delays) == 800
    s, lg = _sizes(short), _sizes(long)
    grown = {k: (v, lg[k]) for k, v in s.items() if lg.get(k) != v}
    assert not grown, f"containers that grew with the run: {grown}"
    assert long.summary()["step_us"]["count"] == 800
