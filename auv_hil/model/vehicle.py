"""Vehicle parameters as data: load, validate and assemble the constant inertia matrices.

A vehicle file is TOML with three tables (``rigid_body``, ``added_mass``, ``damping``) and three
optional ones (``linear_damping``, ``hull``, ``thrusters``: ``auv_hil.model.thrusters``); every
parameter is an inline table ``{ value, unit, source }``. The unit is checked against the unit the
model expects, so a file written in other units fails loudly instead of silently.

Frames: body-fixed FRD axes with the origin at the centre of buoyancy (CB); ``r_g`` and ``r_b`` are
the CG and CB positions in that frame (m). Notation follows SNAME / Fossen (2011).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.model.thrusters import Thrusters, thrusters_from_section
from auv_hil.model.tomlcheck import Section, builtin_names, data_file, load_toml

# key -> expected unit, per table
_RIGID = {"m": "kg", "g": "m/s^2", "B": "N", "rho": "kg/m^3", "length": "m", "diameter": "m",
          "r_g": "m", "r_b": "m", "Ix": "kg*m^2", "Iy": "kg*m^2", "Iz": "kg*m^2",
          "Ixy": "kg*m^2", "Ixz": "kg*m^2", "Iyz": "kg*m^2"}
_ADDED = {"Xudot": "kg", "Yvdot": "kg", "Zwdot": "kg", "Kpdot": "kg*m^2", "Mqdot": "kg*m^2",
          "Nrdot": "kg*m^2", "Yrdot": "kg*m", "Zqdot": "kg*m", "Mwdot": "kg*m", "Nvdot": "kg*m"}
_DAMP = {"Xuu": "kg/m", "Yvv": "kg/m", "Zww": "kg/m", "Kpp": "kg*m^2", "Mqq": "kg*m^2",
         "Nrr": "kg*m^2", "Yrr": "kg*m", "Zqq": "kg*m", "Mww": "kg", "Nvv": "kg"}
# optional: linear damping, D_L = -diag(Xu, Yv, Zw, Kp, Mq, Nr), so D_L nu = -[Xu u, ...]
_LINEAR = {"Xu": "kg/s", "Yv": "kg/s", "Zw": "kg/s", "Kp": "kg*m^2/s", "Mq": "kg*m^2/s",
           "Nr": "kg*m^2/s"}
_POSITIVE = {"m", "g", "B", "rho", "length", "diameter", "Ix", "Iy", "Iz", "height"}
HULL_SHAPES = ("cylinder", "box")
"""The hull's cross-section for the free surface (``dynamics.submerged_fraction``): a horizontal
cylinder of diameter ``height`` (a hull of revolution), or a box ``height`` tall (a frame ROV)."""


def skew(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix S(a) with S(a) b = a x b (Fossen 2011, eq. 2.10)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclass(frozen=True)
class Vehicle:
    """Validated vehicle parameters (SI units) and the derived constant matrices.

    Attributes hold the rigid-body quantities (``m`` kg, ``W``/``B`` N, ``r_g``/``r_b`` m,
    ``I0`` kg m^2 about the body origin), the SNAME added-mass derivatives ``added`` and the
    quadratic damping derivatives ``damping`` (dicts keyed as in the file), and ``sources``.
    ``linear_damping`` (Xu ... Nr, empty when the file has none) and ``thrusters`` (None when
    the file has none) are optional. ``hull_shape`` and ``hull_height`` (m) give the hull's
    vertical extent for the free surface: from the file's ``[hull]`` table, or, where it has
    none, a horizontal cylinder of the file's ``diameter`` (the assumption is stated in
    ``sources["hull"]``).
    """

    name: str
    m: float
    g: float
    B: float
    rho: float
    length: float
    diameter: float
    r_g: np.ndarray
    r_b: np.ndarray
    I0: np.ndarray
    added: dict[str, float]
    damping: dict[str, float]
    sources: dict[str, str] = field(default_factory=dict)
    path: str = ""
    linear_damping: dict[str, float] = field(default_factory=dict)
    thrusters: Thrusters | None = None
    hull_shape: str = "cylinder"
    hull_height: float = 0.0

    @property
    def W(self) -> float:
        """Weight W = m g (N)."""
        return self.m * self.g

    @property
    def M_RB(self) -> np.ndarray:
        """Rigid-body inertia about the body origin (Fossen 2011, eq. 3.44), 6x6."""
        S = skew(self.r_g)
        M = np.zeros((6, 6))
        M[:3, :3] = self.m * np.eye(3)
        M[:3, 3:] = -self.m * S
        M[3:, :3] = self.m * S
        M[3:, 3:] = self.I0
        return M

    @property
    def M_A(self) -> np.ndarray:
        """Added-mass matrix M_A = -[derivatives] (Fossen 2011, eq. 6.43 sign convention), 6x6."""
        a = self.added
        M = np.zeros((6, 6))
        M[0, 0] = a["Xudot"]
        M[1, 1], M[1, 5] = a["Yvdot"], a["Yrdot"]
        M[2, 2], M[2, 4] = a["Zwdot"], a["Zqdot"]
        M[3, 3] = a["Kpdot"]
        M[4, 2], M[4, 4] = a["Mwdot"], a["Mqdot"]
        M[5, 1], M[5, 5] = a["Nvdot"], a["Nrdot"]
        return -M

    @property
    def M(self) -> np.ndarray:
        """System inertia M = M_RB + M_A (Fossen 2011, eq. 6.3), symmetric positive definite."""
        return self.M_RB + self.M_A

    def scaled(self, added_scale: float = 1.0, damping_scale: float = 1.0,
               per_coefficient: dict[str, float] | None = None) -> Vehicle:
        """A copy with added-mass / damping derivatives scaled (model-mismatch studies)."""
        per = per_coefficient or {}
        added = {k: v * added_scale * per.get(k, 1.0) for k, v in self.added.items()}
        damp = {k: v * damping_scale * per.get(k, 1.0) for k, v in self.damping.items()}
        return Vehicle(self.name, self.m, self.g, self.B, self.rho, self.length, self.diameter,
                       self.r_g, self.r_b, self.I0, added, damp, self.sources, self.path,
                       self.linear_damping, self.thrusters, self.hull_shape, self.hull_height)


def _param(sec: Section, key: str, unit: str, n: int | None = None) -> tuple[object, str]:
    tbl = sec.section(key)
    got_unit = tbl.string("unit")
    if got_unit != unit:
        raise tbl.err("unit", f"expected {unit!r}, got {got_unit!r}")
    source = tbl.string("source")
    if n is None:
        lo = 0.0 if key in _POSITIVE else None
        value: object = tbl.number("value", lo=lo, lo_open=key in _POSITIVE)
    else:
        value = tbl.vector("value", n)
    tbl.done()
    return value, source


def vehicle_from_dict(data: dict, where: str) -> Vehicle:
    """Validate a parsed vehicle file; ``where`` names it in error messages."""
    top = Section(data, where)
    name = top.string("name")
    top.string("description", "")
    sources: dict[str, str] = {}
    vals: dict[str, object] = {}
    for table, spec in (("rigid_body", _RIGID), ("added_mass", _ADDED), ("damping", _DAMP)):
        sec = top.section(table)
        for key, unit in spec.items():
            n = 3 if key in ("r_g", "r_b") else None
            vals[key], sources[key] = _param(sec, key, unit, n)
        sec.done()
    linear: dict[str, float] = {}
    if top.has("linear_damping"):
        sec = top.section("linear_damping")
        for key, unit in _LINEAR.items():
            linear[key], sources[key] = _param(sec, key, unit)
            if linear[key] > 0:
                raise sec.err(key, f"linear damping derivative must be <= 0 (it dissipates "
                              f"energy), got {linear[key]}")
        sec.done()
    if top.has("hull"):
        sec = top.section("hull")
        hull_shape = sec.string("shape", choices=HULL_SHAPES)
        hull_height, sources["hull"] = _param(sec, "height", "m")
        sec.done()
    else:
        hull_shape, hull_height = "cylinder", vals["diameter"]
        sources["hull"] = ("assumed: no [hull] table, a horizontal cylinder of the file's "
                           "diameter")
    thrusters = thrusters_from_section(top.section("thrusters")) if top.has("thrusters") else None
    top.done()
    I0 = np.array([[vals["Ix"], -vals["Ixy"], -vals["Ixz"]],
                   [-vals["Ixy"], vals["Iy"], -vals["Iyz"]],
                   [-vals["Ixz"], -vals["Iyz"], vals["Iz"]]], dtype=float)
    veh = Vehicle(name=name, m=vals["m"], g=vals["g"], B=vals["B"], rho=vals["rho"],
                  length=vals["length"], diameter=vals["diameter"],
                  r_g=np.array(vals["r_g"]), r_b=np.array(vals["r_b"]), I0=I0,
                  added={k: vals[k] for k in _ADDED}, damping={k: vals[k] for k in _DAMP},
                  sources=sources, path=where, linear_damping=linear, thrusters=thrusters,
                  hull_shape=hull_shape, hull_height=float(hull_height))
    check_physical(veh, where)
    return veh


def check_physical(veh: Vehicle, where: str) -> None:
    """Reject non-physical parameters: indefinite inertia, added mass or damping of wrong sign."""
    if np.min(np.linalg.eigvalsh(veh.I0)) <= 0:
        raise ConfigError(f"{where}: key 'rigid_body.Ix..Iyz': inertia tensor is not "
                          "positive definite")
    for k in ("Xudot", "Yvdot", "Zwdot", "Kpdot", "Mqdot", "Nrdot"):
        if veh.added[k] > 0:
            raise ConfigError(f"{where}: key 'added_mass.{k}': diagonal added-mass derivative must "
                              f"be <= 0 (SNAME sign, M_A = -derivative), got {veh.added[k]}")
    for k in ("Xuu", "Yvv", "Zww", "Kpp", "Mqq", "Nrr"):
        if veh.damping[k] > 0:
            raise ConfigError(f"{where}: key 'damping.{k}': diagonal damping derivative must be "
                              f"<= 0 (it dissipates energy), got {veh.damping[k]}")
    M_A = veh.M_A
    if not np.allclose(M_A, M_A.T, atol=1e-9):
        raise ConfigError(f"{where}: key 'added_mass': M_A is not symmetric "
                          "(need Yrdot = Nvdot and Zqdot = Mwdot)")
    eig = np.linalg.eigvalsh(0.5 * (veh.M + veh.M.T))
    if eig.min() <= 0:
        raise ConfigError(f"{where}: key 'added_mass': M = M_RB + M_A is not positive definite "
                          f"(smallest eigenvalue {eig.min():.4g})")


def builtin_vehicles() -> list[str]:
    """Names of the vehicle files shipped with the package."""
    return builtin_names("vehicles")


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a built-in vehicle by name (``naminow-d``, ``remus100``) or a TOML file by path."""
    path = data_file("vehicles", name_or_path)
    return vehicle_from_dict(load_toml(path), str(path))


def require_thrusters(vehicle: str):
    """The vehicle's thrusters; ConfigError if its file has no [thrusters] table."""
    veh = load_vehicle(vehicle)
    if veh.thrusters is None:
        raise ConfigError(f"vehicle {veh.name} ({veh.path}) has no [thrusters] table: the "
                          "ardupilot-json profile maps the firmware's PWM through it")
    return veh
