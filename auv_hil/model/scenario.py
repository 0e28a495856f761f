"""Scenarios as data: vehicle, timing, initial state, reference schedule, current, INS noise, seed.

Built-in scenarios live in ``auv_hil/model/data/scenarios``; any TOML file of the same layout can be
given by path. Validation errors name the file and the dotted key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from auv_hil.model.current import Current, current_from_section
from auv_hil.model.motion import Motion, motion_from_section, moved, velocity
from auv_hil.model.navigation import Navigation, navigation_from_section
from auv_hil.model.tomlcheck import Section, builtin_names, data_file, load_toml


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Times in s, eta in NED (m, rad), nu in body FRD (m/s, rad/s)."""

    name: str
    vehicle: str
    duration_s: float
    Ts: float
    physics_rate_hz: float
    eta0: np.ndarray
    nu0: np.ndarray
    ref_times: np.ndarray
    ref_etas: np.ndarray
    current: Current
    ins_sigma: np.ndarray
    ins_noise: bool
    ins_rate_hz: float
    seed: int
    path: str = ""
    origin_depth: float = 0.0
    """Depth (m) of the scenario's NED origin below the sea surface: the surface is at
    z = -origin_depth. 0 (the default): z is the depth."""
    motions: tuple[Motion, ...] = ()
    """The target's ``[[motion]]`` entries (``auv_hil.model.motion``)."""
    navigation: Navigation | None = None
    """The ``[navigation]`` table (``auv_hil.model.navigation``): the autopilot's sensors when
    a firmware flies the scenario; None: the firmware's own (GPS)."""

    @property
    def surface_z(self) -> float:
        """NED z (m) of the sea surface in the scenario's frame."""
        return -self.origin_depth

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return 1.0 / self.physics_rate_hz

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.Ts * self.physics_rate_hz))

    @property
    def n_control(self) -> int:
        """Number of control periods in the run."""
        return int(round(self.duration_s / self.Ts))

    def eta_ref(self, t: float) -> np.ndarray:
        """The target at time t: the schedule's (the last entry whose time is <= t), moved by
        the scenario's motions."""
        i = int(np.searchsorted(self.ref_times, t + 1e-9, side="right")) - 1
        pose = self.ref_etas[max(i, 0)]
        return moved(pose, self.motions, t) if self.motions else pose

    def ref_velocity(self, t: float) -> np.ndarray:
        """The target's velocity at time t (6,; m/s, rad/s): its motions' (a schedule's steps
        have none)."""
        return velocity(self.motions, t)

    def with_(self, **kw) -> Scenario:
        """A modified copy (``dataclasses.replace``)."""
        return replace(self, **kw)


def scenario_from_dict(data: dict, where: str) -> Scenario:
    """Validate a parsed scenario file."""
    top = Section(data, where)
    name = top.string("name")
    top.string("description", "")
    vehicle = top.string("vehicle")
    duration = top.number("duration_s", lo=0.0, lo_open=True)
    Ts = top.number("Ts", lo=0.0, lo_open=True)
    rate = top.number("physics_rate_hz", 100.0, lo=0.0, lo_open=True)
    seed = top.integer("seed", 0, lo=0)
    origin_depth = top.number("origin_depth", 0.0, lo=0.0)
    sub = Ts * rate
    if abs(sub - round(sub)) > 1e-6 or round(sub) < 1:
        raise top.err("Ts", f"must be a whole number of physics steps (Ts * physics_rate_hz = "
                      f"{sub:g})")
    init = top.section("initial", {})
    eta0 = np.array(init.vector("eta", 6, [0.0] * 6))
    nu0 = np.array(init.vector("nu", 6, [0.0] * 6))
    init.done()
    if abs(eta0[4]) >= math.pi / 2:
        raise init.err("eta", "initial pitch must satisfy |theta| < pi/2")
    refs = top.raw("reference")
    if not isinstance(refs, list) or not refs:
        raise top.err("reference", "must be a non-empty array of tables [[reference]]")
    times, etas = [], []
    for i, r in enumerate(refs):
        sec = Section(r, where, f"reference[{i}]")
        times.append(sec.number("t", lo=0.0))
        etas.append(sec.vector("eta", 6))
        sec.done()
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise top.err("reference", "times must be strictly increasing")
    raw = top.raw("motion", [])
    if not isinstance(raw, list):
        raise top.err("motion", "must be an array of tables [[motion]]")
    motions = tuple(motion_from_section(Section(m, where, f"motion[{i}]"))
                    for i, m in enumerate(raw))
    current = current_from_section(top.section("current", {}))
    ins = top.section("ins", {})
    sigma = np.array(ins.vector("sigma", 12, [0.0] * 12, lo=0.0))
    noise = ins.boolean("noise", True)
    ins_rate = ins.number("rate_hz", 50.0, lo=0.0, lo_open=True)
    ins.done()
    nav = navigation_from_section(top.section("navigation")) if top.has("navigation") else None
    top.done()
    return Scenario(name, vehicle, duration, Ts, rate, eta0, nu0, np.array(times),
                    np.array(etas), current, sigma, noise, ins_rate, seed, where, origin_depth,
                    motions, nav)


def builtin_scenarios() -> list[str]:
    """Names of the scenario files shipped with the package."""
    return builtin_names("scenarios")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a scenario TOML file by path."""
    path = data_file("scenarios", name_or_path)
    return scenario_from_dict(load_toml(path), str(path))
