"""In-process closed loop: plant + INS + controller, one control period at a time.

This is the reference run that every transport must reproduce in lockstep: at each control
instant t_k = k Ts the INS samples the true state (seeded noise), the sample crosses the link
model (the float32 fields of ODOMETRY), the controller computes tau_k, which crosses the link as
float32 too, and the plant integrates Ts under the zero-order hold: the first ``delay_steps``
physics steps still hold tau_{k-1} (the controller's compute delay in simulated time), the rest
hold tau_k.

A run the plant cannot integrate any further (a non-finite state: ``NumericalError``) ends
there: the log is cut at the last finite state and says why in ``failure``; it is judged
(``metrics``) as diverged, reason "numerical", and never raised. A hull that rolls over is
simulated to the end like any other run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from auv_hil.controllers.base import Controller
from auv_hil.errors import NumericalError
from auv_hil.link.wire.messages import state_on_wire, wrench_on_wire
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import Scenario
from auv_hil.offline.metrics import AXES, metrics
from auv_hil.sim.plant import INS, Plant, hold_and_step

__all__ = ["AXES", "RunLog", "metrics", "run_closed_loop"]


@dataclass
class RunLog:
    """Time series of one run: control instants t (s), true state x (n+1 x 12), reference,
    applied wrench tau (n x 6), per-step controller wall time (us) and flags; ``failure``
    says why the run ended early (None: it ran to the end). ``broach_z``: the NED z (m) of
    the CB above which the hull breaks the sea surface (-inf: no surface), for the metrics'
    *broached* rule; ``surface_s`` the time the hull spent there (s)."""

    t: np.ndarray
    x: np.ndarray
    ref: np.ndarray
    tau: np.ndarray
    step_us: np.ndarray
    qp_failures: int = 0
    fallbacks: int = 0
    saturated_steps: int = 0
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)
    failure: str | None = None
    broach_z: float = -math.inf
    surface_s: float = 0.0


def run_closed_loop(sc: Scenario, model: Model, controller: Controller,
                    seed: int | None = None, delay_steps: int = 0,
                    give_velocity: bool = False) -> RunLog:
    """Simulate the scenario with ``controller`` in the loop; INS seeded by ``seed`` (default
    the scenario's); ``delay_steps`` physics steps of compute delay per period.
    ``give_velocity``: hand the target's velocity (the scenario's motions) to a controller
    that follows targets (``target_velocity``), as an operator's velocity fields would; else
    it estimates it from the target's poses."""
    plant = Plant.for_scenario(sc, model)
    ins = INS.for_scenario(sc, seed)
    controller.reset()
    n = sc.n_control
    xs = np.empty((n + 1, 12))
    refs = np.empty((n + 1, 6))
    taus = np.empty((n, 6))
    step_us = np.empty(n)
    fallbacks = sat = 0
    applied = np.zeros(6)
    failure = None
    t0 = time.perf_counter()
    for k in range(n):
        tk = k * sc.Ts
        xs[k], refs[k] = plant.x, sc.eta_ref(tk)
        if give_velocity and hasattr(controller, "target_velocity"):
            controller.target_velocity = sc.ref_velocity(tk)
        meas = ins.measure(plant.x)
        eta_m, nu_m = state_on_wire(meas[:6], meas[6:])
        tau = wrench_on_wire(controller.step(tk, eta_m, nu_m, refs[k]))
        taus[k], step_us[k] = tau, controller.info.step_us
        fallbacks += controller.info.fallback
        sat += controller.info.saturated
        try:
            hold_and_step(plant, applied, tau, sc.substeps, delay_steps)
        except NumericalError as exc:   # the plant cannot go on: cut the log at instant k
            failure, n = str(exc), k
            break
        applied = tau
    else:
        xs[n], refs[n] = plant.x, sc.eta_ref(n * sc.Ts)
    wall = time.perf_counter() - t0
    return RunLog(np.arange(n + 1) * sc.Ts, xs[:n + 1], refs[:n + 1], taus[:n], step_us[:n],
                  controller.qp_failures, fallbacks, sat, wall, failure=failure,
                  broach_z=plant.broach_z, surface_s=plant.surface_s)
