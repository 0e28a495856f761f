"""Ocean current models nu_c(t), body frame (paper sec. 2.2).

The paper states the current directly in the body frame, nu_c = [u_c v_c w_c 0 0 0] with
u_c = v_c = V_c cos(beta_c t) + d_c and w_c = V_c sin(beta_c t) + d_c (m/s); beta_c in rad/s.
``offset_on_heave = false`` reproduces the authors' code, which leaves d_c out of w_c.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_hil.model.tomlcheck import Section

KINDS = ("none", "constant", "paper")


@dataclass(frozen=True)
class Current:
    """A current model; call :meth:`nu_c` for the 6-vector at time t (s)."""

    kind: str = "none"
    V_c: float = 0.0
    beta_c: float = 0.0
    d_c: float = 0.0
    offset_on_heave: bool = True
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def nu_c(self, t: float) -> np.ndarray:
        """Current velocity in the body frame at time t: [u_c v_c w_c 0 0 0] (m/s)."""
        out = np.zeros(6)
        if self.kind == "paper":
            c = self.V_c * math.cos(self.beta_c * t) + self.d_c
            s = self.V_c * math.sin(self.beta_c * t) + (self.d_c if self.offset_on_heave else 0.0)
            out[0] = out[1] = c
            out[2] = s
        elif self.kind == "constant":
            out[:3] = self.velocity
        return out


def current_from_section(sec: Section) -> Current:
    """Parse and validate a ``[current]`` table."""
    kind = sec.string("kind", "none", choices=KINDS)
    if kind == "none":
        cur = Current()
    elif kind == "constant":
        cur = Current(kind, velocity=tuple(sec.vector("velocity", 3)))
    else:
        cur = Current(kind, V_c=sec.number("V_c", lo=0.0), beta_c=sec.number("beta_c"),
                      d_c=sec.number("d_c", 0.0), offset_on_heave=sec.boolean("offset_on_heave",
                                                                              True))
    sec.done()
    return cur
