"""Shared fixtures: the two vehicle models and a session-wide cache of closed-loop comparisons."""

from __future__ import annotations

import pytest

import auv_hil  # noqa: F401  (pins BLAS threads before numpy loads)
from auv_hil.model.dynamics import Model  # noqa: E402
from auv_hil.model.vehicle import load_vehicle  # noqa: E402


@pytest.fixture(scope="session")
def naminow() -> Model:
    return Model.from_vehicle(load_vehicle("naminow-d"))


@pytest.fixture(scope="session")
def remus() -> Model:
    return Model.from_vehicle(load_vehicle("remus100"))


@pytest.fixture(scope="session")
def comparisons():
    """compare() of all three controllers on both built-in scenarios, computed once."""
    from auv_hil.offline.compare import compare
    return {sc: compare(sc, ["mpc1", "mpc2", "mpc3"]) for sc in ("no-current", "max-current")}
