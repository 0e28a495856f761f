"""Thrusters as vehicle data: ArduSub's frame, where each thruster pushes, and its PWM -> thrust
curve; the map PWM -> per-thruster thrust -> body wrench tau.

A vehicle file's optional ``[thrusters]`` table names the ArduSub frame it matches
(``vectored``: FRAME_CONFIG 1, 6 thrusters; ``vectored_6dof``: FRAME_CONFIG 2, 8 thrusters) and
gives the thrusters in one of two layouts:

* ``layout = "factors"``: ArduSub's own motor factor table for that frame, with the moments at a
  ``mount_radius`` (m). Thruster i's wrench per newton of thrust is
  ``[forward, lateral, -throttle, roll r, pitch r, yaw r]`` of its factors, the model ArduSub's
  SITL physics uses;
* ``layout = "geometry"``: per thruster a position (m, body FRD from the CB) and the unit
  direction of positive thrust; its wrench per newton is ``[d; r x d]`` (Fossen 2011, eq. 11.7).
  Each thruster must push the way ArduSub's factor table for the frame expects (the mixer drives
  it by that table), which is checked on load.

The curve maps the PWM pulse to thrust: ``o = (pwm - pwm_neutral) / pwm_half_range``, zero thrust
inside ``|pwm - pwm_neutral| < deadband``, else ``quadratic``: ``T_max o |o|`` (ArduSub's SITL)
or ``linear``: ``T_max o``; ``o`` is clipped to [-1, 1].

The factor tables are ArduSub's (as read from its
source): per motor ``(roll, pitch, yaw, throttle, forward, lateral)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_hil.model.tomlcheck import Section

FACTOR_AXES = ("roll", "pitch", "yaw", "throttle", "forward", "lateral")
FRAMES: dict[str, tuple[int, tuple[tuple[float, ...], ...]]] = {
    # name: (ArduSub FRAME_CONFIG, per motor (roll, pitch, yaw, throttle, forward, lateral))
    "vectored": (1, (
        (0, 0, 1, 0, -1, 1), (0, 0, -1, 0, -1, -1), (0, 0, -1, 0, 1, 1), (0, 0, 1, 0, 1, -1),
        (1, 0, 0, -1, 0, 0), (-1, 0, 0, -1, 0, 0))),
    "vectored_6dof": (2, (
        (0, 0, 1, 0, -1, 1), (0, 0, -1, 0, -1, -1), (0, 0, -1, 0, 1, 1), (0, 0, 1, 0, 1, -1),
        (1, -1, 0, -1, 0, 0), (-1, -1, 0, -1, 0, 0), (1, 1, 0, -1, 0, 0), (-1, 1, 0, -1, 0, 0))),
}
LAYOUTS = ("factors", "geometry")
CURVES = ("quadratic", "linear")
_UNIT_TOL = 1e-3


def factor_table(frame: str) -> np.ndarray:
    """ArduSub's motor factors of ``frame``, n x 6 in FACTOR_AXES order."""
    return np.array(FRAMES[frame][1], float)


def factor_wrench(factors: np.ndarray, radius: float) -> np.ndarray:
    """6 x n wrench per newton of thrust of the factor model: forces along (forward, lateral,
    -throttle), moments (roll, pitch, yaw) factors times ``radius`` (m)."""
    f = np.asarray(factors, float)
    return np.vstack((f[:, 4], f[:, 5], -f[:, 3], radius * f[:, 0], radius * f[:, 1],
                      radius * f[:, 2]))


def geometry_wrench(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """6 x n wrench per newton of thrust of thrusters at ``positions`` pushing along
    ``directions`` (body FRD): [d; r x d] (Fossen 2011, eq. 11.7)."""
    r, dvec = np.asarray(positions, float), np.asarray(directions, float)
    return np.vstack((dvec.T, np.cross(r, dvec).T))


@dataclass(frozen=True)
class Thrusters:
    """A validated thruster set. ``A`` (6 x n) maps per-thruster thrust (N) to the body wrench
    [X Y Z K M N] (N, N m); PWM in microseconds."""

    frame: str
    layout: str
    A: np.ndarray
    max_thrust: float
    curve: str
    pwm_neutral: float
    pwm_half_range: float
    deadband: float
    sources: dict[str, str]

    @property
    def n(self) -> int:
        return self.A.shape[1]

    @property
    def frame_config(self) -> int:
        """ArduSub's FRAME_CONFIG parameter for this frame."""
        return FRAMES[self.frame][0]

    @property
    def factors(self) -> np.ndarray:
        return factor_table(self.frame)

    def output(self, pwm) -> np.ndarray:
        """Normalised output o in [-1, 1] of each PWM (0 inside the dead band, and for a pulse
        of 0: no signal, the ESC is not driven)."""
        p = np.asarray(pwm, float)
        o = np.clip((p - self.pwm_neutral) / self.pwm_half_range, -1.0, 1.0)
        return np.where((np.abs(p - self.pwm_neutral) < self.deadband) | (p == 0), 0.0, o)

    def thrust_of_output(self, o) -> np.ndarray:
        """Thrust (N) of normalised outputs o (dead band not applied here)."""
        o = np.clip(np.asarray(o, float), -1.0, 1.0)
        return self.max_thrust * (o * np.abs(o) if self.curve == "quadratic" else o)

    def output_of_thrust(self, f) -> np.ndarray:
        """The normalised output that gives thrust f (N), clipped to [-1, 1]: the curve's
        inverse."""
        u = np.clip(np.asarray(f, float) / self.max_thrust, -1.0, 1.0)
        return np.sign(u) * np.sqrt(np.abs(u)) if self.curve == "quadratic" else u

    def thrust(self, pwm) -> np.ndarray:
        """Per-thruster thrust (N) of the PWM pulses (us), one per thruster."""
        return self.thrust_of_output(self.output(pwm))

    def wrench(self, pwm) -> np.ndarray:
        """Body wrench tau = A f(pwm) (N, N m) of one PWM per thruster."""
        return self.A @ self.thrust(pwm)

    def pwm_valid(self, pwm) -> bool:
        """Whether every pulse is within the range the curve covers (neutral +- half range)."""
        p = np.asarray(pwm, float)
        return bool(np.all(np.abs(p - self.pwm_neutral) <= self.pwm_half_range))


def _param(sec: Section, key: str, unit: str, lo: float | None = 0.0, lo_open: bool = True,
           n: int | None = None):
    tbl = sec.section(key)
    got = tbl.string("unit")
    if got != unit:
        raise tbl.err("unit", f"expected {unit!r}, got {got!r}")
    source = tbl.string("source")
    value = (tbl.vector("value", n) if n is not None
             else tbl.number("value", lo=lo, lo_open=lo_open))
    tbl.done()
    return value, source


def thrusters_from_section(sec: Section) -> Thrusters:
    """Parse and validate a ``[thrusters]`` table (errors name the file and the dotted key)."""
    frame = sec.string("frame", choices=FRAMES)
    layout = sec.string("layout", choices=LAYOUTS)
    curve = sec.string("curve", choices=CURVES)
    sources: dict[str, str] = {}
    t_max, sources["max_thrust"] = _param(sec, "max_thrust", "N")
    neutral, sources["pwm_neutral"] = _param(sec, "pwm_neutral", "us")
    half, sources["pwm_half_range"] = _param(sec, "pwm_half_range", "us")
    dead, sources["deadband"] = _param(sec, "deadband", "us", lo=0.0, lo_open=False)
    if dead >= half:
        raise sec.err("deadband", f"must be below pwm_half_range ({half:g} us), got {dead:g}")
    factors = factor_table(frame)
    n = len(factors)
    if layout == "factors":
        radius, sources["mount_radius"] = _param(sec, "mount_radius", "m")
        A = factor_wrench(factors, radius)
    else:
        sources["geometry"] = sec.string("geometry_source")
        motors = sec.raw("motor")
        if not isinstance(motors, list) or len(motors) != n:
            raise sec.err("motor", f"frame {frame} has {n} thrusters: need {n} [[thrusters.motor]]"
                          f" tables, got {len(motors) if isinstance(motors, list) else motors!r}")
        pos, dirs = [], []
        for i, m in enumerate(motors):
            ms = Section(m, sec.where, f"{sec.key}.motor[{i}]")
            pos.append(ms.vector("position", 3))
            d = ms.vector("direction", 3)
            if abs(math.hypot(*d) - 1.0) > _UNIT_TOL:
                raise ms.err("direction", f"must be a unit vector, |d| = {math.hypot(*d):.4g}")
            dirs.append(d)
            ms.done()
        A = geometry_wrench(np.array(pos), np.array(dirs))
        check_signs(A, factors, sec)
    sec.done()
    return Thrusters(frame, layout, A, t_max, curve, neutral, half, dead, sources)


def check_signs(A: np.ndarray, factors: np.ndarray, sec: Section) -> None:
    """ConfigError unless each thruster's wrench has the sign of ArduSub's factor on every axis
    the factor table drives it on (the mixer would otherwise push the wrong way)."""
    ref = factor_wrench(factors, 1.0)
    names = ("forward (X)", "lateral (Y)", "throttle (-Z)", "roll (K)", "pitch (M)", "yaw (N)")
    for i in range(A.shape[1]):
        for ax in range(6):
            if ref[ax, i] != 0 and np.sign(A[ax, i]) != np.sign(ref[ax, i]):
                raise sec.err(f"motor[{i}]", f"thruster {i + 1} pushes {A[ax, i]:+.3g} on "
                              f"{names[ax]}, but ArduSub's factor table drives it with sign "
                              f"{ref[ax, i]:+.0f} there")
