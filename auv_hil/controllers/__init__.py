"""The three predictive controllers and the factory that builds them by preset name (behind
the approach planner when the preset has one)."""

from __future__ import annotations

from dataclasses import fields

from auv_hil.controllers.approach import ApproachController
from auv_hil.controllers.base import Controller, StepInfo
from auv_hil.controllers.mpc1 import MPC1
from auv_hil.controllers.mpc2 import MPC2
from auv_hil.controllers.mpc3 import MPC3
from auv_hil.controllers.pid import PID
from auv_hil.controllers.scaling import scale_tuning
from auv_hil.controllers.tuning import PRESETS, VEHICLE_SCALED, MPCTuning, PIDTuning
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model

ALGORITHMS = {"mpc1": MPC1, "mpc2": MPC2, "mpc3": MPC3, "pid": PID}

__all__ = ["ApproachController", "Controller", "StepInfo", "MPC1", "MPC2", "MPC3", "MPCTuning",
           "PID", "PIDTuning", "PRESETS", "make_controller"]


def make_controller(name: str, model: Model, Ts: float, qp: str | None = None,
                    kernels: str = "compiled", **overrides) -> Controller:
    """Build a controller from a preset name (``mpc1``, ``mpc1-robust``, ``mpc2``, ``mpc3``) for
    the control period Ts (s) -- a preset in ``VEHICLE_SCALED`` carried over to the model's
    vehicle (``auv_hil.controllers.scaling``) -- optionally overriding the QP backend and tuning
    fields (:class:`MPCTuning`). ``kernels="numpy"`` gives the numpy reference instead of the
    compiled path (``auv_hil.model.packing.KERNELS``). An unknown name or tuning field raises
    :class:`ConfigError`."""
    if name not in PRESETS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(PRESETS)}")
    algo, tuning = PRESETS[name]
    if name in VEHICLE_SCALED:      # the weights and limits for this vehicle and Ts
        tuning = scale_tuning(tuning, model, Ts, *VEHICLE_SCALED[name])
    if qp is not None and isinstance(tuning, MPCTuning):   # the PID solves no QP
        overrides["qp"] = qp
    if overrides:
        unknown = set(overrides) - {f.name for f in fields(tuning)}
        if unknown:
            raise ConfigError(f"unknown tuning field(s) {', '.join(sorted(unknown))} for "
                              f"controller {name!r}")
        tuning = tuning.with_(**overrides)
    ctrl = ALGORITHMS[algo](model, Ts, tuning, kernels=kernels)
    ctrl.name = name
    if tuning.approach is not None:
        ctrl = ApproachController(ctrl, tuning.approach)
    return ctrl
