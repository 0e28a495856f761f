"""Moving targets in scenarios: a dock that drifts, circles or heaves, without a dense schedule.

A scenario's ``[[motion]]`` entries move its target: the reference at time t is the scheduled
target (``[[reference]]``) plus each motion's displacement since its start. Every motion runs
from ``start_s`` (default 0) to ``end_s`` (default: the end of the run) and then holds where it
got to. Kinds, their fields and units (NED m, rad; s):

* ``line``: ``velocity_mps`` = [vx, vy, vz] (m/s, NED): a straight drift;
* ``circle``: ``radius_m``, ``speed_mps`` (m/s along the circle, > 0), ``turn`` ("right":
  clockwise seen from above, the default, or "left"), ``heading`` ("tangent": the target's yaw
  is its direction of motion, so it crosses +-pi on every turn; or "fixed": the scheduled yaw),
  ``course_rad`` (the direction of motion at the start, default 0: north). It starts at the
  scheduled pose;
* ``heave``: ``amplitude_m``, ``frequency_hz``: z moves by a sin(2 pi f (t - start)).

The target's velocity is known analytically (:func:`velocity`) for runs that feed it forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_hil.model.tomlcheck import Section

KINDS = ("line", "circle", "heave")


@dataclass(frozen=True)
class Motion:
    """One validated ``[[motion]]`` entry (see the module docstring)."""

    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    speed: float = 0.0
    turn: float = 1.0            # +1 right (clockwise from above, NED), -1 left
    tangent: bool = True
    course: float = 0.0
    amplitude: float = 0.0
    frequency: float = 0.0

    def _tau(self, t: float) -> float:
        return min(max(t, self.start_s), self.end_s) - self.start_s

    def offset(self, t: float) -> tuple[np.ndarray, float | None]:
        """(displacement of the pose (6,) at time t, the yaw it sets or None)."""
        s = self._tau(t)
        out = np.zeros(6)
        if self.kind == "line":
            out[:3] = np.asarray(self.velocity) * s
            return out, None
        if self.kind == "heave":
            out[2] = self.amplitude * math.sin(2 * math.pi * self.frequency * s)
            return out, None
        th = self.turn * self.speed * s / self.radius          # turned so far (rad)
        c, sn = math.cos(self.course), math.sin(self.course)
        # along the initial course a = R sin(th), to its side (right for turn +1) R (1 - cos th)
        along, side = self.radius * math.sin(abs(th)), self.radius * (1 - math.cos(th))
        out[0] = along * c - side * sn * self.turn
        out[1] = along * sn + side * c * self.turn
        return out, (math.remainder(self.course + th, 2 * math.pi) if self.tangent else None)

    def velocity_at(self, t: float) -> np.ndarray:
        """The displacement's rate at time t (6,; m/s, rad/s): zero outside [start, end]."""
        out = np.zeros(6)
        if not (self.start_s <= t < self.end_s):
            return out
        s = t - self.start_s
        if self.kind == "line":
            out[:3] = self.velocity
        elif self.kind == "heave":
            w = 2 * math.pi * self.frequency
            out[2] = self.amplitude * w * math.cos(w * s)
        else:
            th = self.turn * self.speed * s / self.radius
            out[0] = self.speed * math.cos(self.course + th)
            out[1] = self.speed * math.sin(self.course + th)
            if self.tangent:
                out[5] = self.turn * self.speed / self.radius
        return out


def motion_from_section(sec: Section) -> Motion:
    """Validate one ``[[motion]]`` table."""
    kind = sec.string("kind", choices=KINDS)
    start = sec.number("start_s", 0.0, lo=0.0)
    end = sec.number("end_s", lo=start, lo_open=True) if sec.has("end_s") else math.inf
    if kind == "line":
        m = Motion(kind, start, end, velocity=tuple(sec.vector("velocity_mps", 3)))
    elif kind == "heave":
        m = Motion(kind, start, end, amplitude=sec.number("amplitude_m", lo=0.0),
                   frequency=sec.number("frequency_hz", lo=0.0, lo_open=True))
    else:
        turn = sec.string("turn", "right", choices=("right", "left"))
        heading = sec.string("heading", "tangent", choices=("tangent", "fixed"))
        m = Motion(kind, start, end, radius=sec.number("radius_m", lo=0.0, lo_open=True),
                   speed=sec.number("speed_mps", lo=0.0, lo_open=True),
                   turn=1.0 if turn == "right" else -1.0, tangent=heading == "tangent",
                   course=sec.number("course_rad", 0.0))
    sec.done()
    return m


def moved(pose: np.ndarray, motions: tuple[Motion, ...], t: float) -> np.ndarray:
    """The scheduled ``pose`` (6,) moved by every motion at time t."""
    out = np.array(pose, float)
    for m in motions:
        d, yaw = m.offset(t)
        out += d
        if yaw is not None:
            out[5] = yaw
    return out


def velocity(motions: tuple[Motion, ...], t: float) -> np.ndarray:
    """The target's velocity at time t (6,; m/s, rad/s), the sum of the motions'."""
    out = np.zeros(6)
    for m in motions:
        out += m.velocity_at(t)
    return out
