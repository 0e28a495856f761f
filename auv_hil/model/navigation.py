"""Underwater navigation as data: which set-up feeds the autopilot's estimator, and the figures
of its sensors (a scenario's ``[navigation]`` table).

Two set-ups (:data:`MODES`):

* ``gps``: the firmware's own simulated GPS, barometer and compass (ArduPilot SITL's defaults).
  No submerged vehicle has a GPS: this mirrors a vehicle at the surface, or a bench.
* ``dvl``: GPS off; a Doppler velocity log (velocity over ground in the body frame, at its
  rate and noise) and a dock-relative position fix (a visual marker on the dock, or a USBL),
  sent to the firmware as a companion computer's drivers send them (VISION_POSITION_DELTA,
  VISION_POSITION_ESTIMATE), depth from the pressure sensor, heading from the compass. This
  mirrors a BlueROV2 with a Water Linked DVL A50 on BlueOS and a camera that sees a fiducial
  marker on the dock.

Layout (every figure a ``{ value, unit, source }`` table, as in the vehicle files)::

    [navigation]
    default = "dvl"                      # the set-up used unless one is asked for
    [navigation.dvl]
    rate_hz = { value = 10.0, unit = "Hz", source = "..." }
    sigma = { value = 0.001, unit = "m/s", source = "..." }     # per axis, white, body frame
    max_speed = { value = 2.0, unit = "m/s", source = "..." }   # beyond it: no measurement
    [navigation.fix]
    kind = "marker"                      # or "usbl": says what it stands for
    rate_hz = { value = 5.0, unit = "Hz", source = "..." }
    sigma = { value = 0.005, unit = "m", source = "..." }       # per axis, white, NED
    sigma_yaw = { value = 0.01, unit = "rad", source = "..." }
"""

from __future__ import annotations

from dataclasses import dataclass

from auv_hil.model.tomlcheck import Section

MODES = ("gps", "dvl")
FIX_KINDS = ("marker", "usbl")


@dataclass(frozen=True)
class Figure:
    """One sensor figure: its value (in ``unit``) and where it comes from."""

    value: float
    unit: str
    source: str


@dataclass(frozen=True)
class Dvl:
    """A DVL: body-frame velocity over ground, ``rate_hz`` (Hz), white noise ``sigma`` (m/s)
    per axis, no measurement above ``max_speed`` (m/s)."""

    rate_hz: Figure
    sigma: Figure
    max_speed: Figure


@dataclass(frozen=True)
class DockFix:
    """A dock-relative position fix: NED position (m) and heading (rad) at ``rate_hz`` (Hz),
    white noise ``sigma`` (m) per axis and ``sigma_yaw`` (rad)."""

    kind: str
    rate_hz: Figure
    sigma: Figure
    sigma_yaw: Figure


@dataclass(frozen=True)
class Navigation:
    """A scenario's navigation: the default set-up (one of :data:`MODES`) and, for ``dvl``,
    its sensors."""

    default: str
    dvl: Dvl
    fix: DockFix


def _figure(sec: Section, key: str, unit: str, *, positive: bool = True) -> Figure:
    tbl = sec.section(key)
    got = tbl.string("unit")
    if got != unit:
        raise tbl.err("unit", f"expected {unit!r}, got {got!r}")
    value = tbl.number("value", lo=0.0, lo_open=positive)
    source = tbl.string("source")
    tbl.done()
    return Figure(value, unit, source)


def navigation_from_section(sec: Section) -> Navigation:
    """Validate a ``[navigation]`` table (module docstring); errors name the file and key."""
    default = sec.string("default", choices=MODES)
    d = sec.section("dvl")
    dvl = Dvl(_figure(d, "rate_hz", "Hz"), _figure(d, "sigma", "m/s", positive=False),
              _figure(d, "max_speed", "m/s"))
    d.done()
    f = sec.section("fix")
    fix = DockFix(f.string("kind", choices=FIX_KINDS), _figure(f, "rate_hz", "Hz"),
                  _figure(f, "sigma", "m", positive=False),
                  _figure(f, "sigma_yaw", "rad", positive=False))
    f.done()
    sec.done()
    return Navigation(default, dvl, fix)
