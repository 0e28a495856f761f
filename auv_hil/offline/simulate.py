"""Open-loop simulation of the plant under a constant wrench (``auv-hil simulate``)."""

from __future__ import annotations

import csv
from collections.abc import Sequence

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.sim.plant import Plant

STATE_HEADER = ["t", "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r"]


def simulate_open_loop(scenario: str, wrench: Sequence[float], duration: float | None = None,
                       vehicle: str | None = None) -> list[list[float]]:
    """Rows [t, eta..., nu...] of the true state at every physics step, from t = 0."""
    sc = load_scenario(scenario)
    model = Model.from_vehicle(load_vehicle(vehicle or sc.vehicle))
    T = sc.duration_s if duration is None else float(duration)
    if not T > 0:
        raise ConfigError(f"duration must be > 0 s, got {T}")
    plant = Plant.for_scenario(sc, model)
    tau = np.asarray(wrench, float)
    rows = [[0.0, *plant.x]]
    for _ in range(int(round(T / sc.dt))):
        plant.step(tau)
        rows.append([plant.t, *plant.x])
    return rows


def write_csv(path: str, rows: list[list[float]]) -> None:
    """Write state rows with the standard header."""
    try:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(STATE_HEADER)
            w.writerows([f"{v:.9g}" for v in r] for r in rows)
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc}") from None
