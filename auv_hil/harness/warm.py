"""Fill the compiled-kernel cache at install time (``auv-hil warm-cache``).

numba compiles the plant's and the controllers' kernels on first use and keeps the machine code
in a cache: next to the sources, or in ``NUMBA_CACHE_DIR`` (the units set it to their
``CacheDirectory``). A service started on an empty cache compiles for many seconds before it can
say READY, past a watchdog's patience. ``make install`` and ``make install-systemd`` therefore run
this once, so that the first start of a freshly installed service loads kernels instead.

What is warmed is what a service runs: the plant's RK4 kernel, the bridge's predictor, and every
controller preset through the bridge's own warm-up (the steady-state path included).
"""

from __future__ import annotations

import os
import time

import numpy as np

from auv_hil.service.progress import bar


def warm_cache(scenario: str = "max-current", progress: bool = False) -> dict:
    """Load or compile every kernel a service uses; returns the time taken per part (s) and
    where the cache is. ``progress``: a bar of the parts done, with its ETA, on stderr."""
    from auv_hil.controllers import PRESETS, make_controller
    from auv_hil.controllers.warmup import warm_up
    from auv_hil.model.dynamics import Model
    from auv_hil.model.scenario import load_scenario
    from auv_hil.model.vehicle import load_vehicle
    from auv_hil.sim.plant import Plant
    from auv_hil.sim.predictor import Predictor

    sc = load_scenario(scenario)
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    took = {}
    done = bar(1 + len(PRESETS), "warm-cache", "part", progress)
    t0 = time.perf_counter()
    Plant(model, sc.current, sc.dt, sc.eta0, sc.nu0).step(np.zeros(6), 2)
    Predictor(model)(sc.eta0, sc.nu0, np.zeros(6), 0.02)
    took["plant_and_predictor"] = time.perf_counter() - t0
    done.update(1)
    for name in sorted(PRESETS):
        done.set_postfix_str(name)
        t0 = time.perf_counter()
        warm_up(make_controller(name, model, sc.Ts), sc.eta0, sc.nu0,
                sc.eta_ref(sc.duration_s))
        took[name] = time.perf_counter() - t0
        done.update(1)
    done.close()
    return {"cache_dir": os.environ.get("NUMBA_CACHE_DIR", "(next to the sources)"),
            "seconds": took}
