"""ArduSub's MANUAL mode as a map MANUAL_CONTROL -> thruster PWM, and its inverse for a body
wrench, from the vehicle's thruster data (``auv_hil.model.thrusters``) and the joystick gain.

What ArduSub does with MANUAL_CONTROL in MANUAL mode, measured on the SITL firmware (frame
vectored_6dof, JS_GAIN_DEFAULT 0.5; the figures are in ``docs/operations.md``):

* the stick axes are scaled by the joystick gain g: forward = g x / 1000, lateral = g y / 1000,
  yaw = g r / 1000, throttle = g (z - 500) / 500 (up positive); pitch = s / 400 and roll =
  t / 400 (the s, t extensions; not scaled by the gain), each clipped to [-1, 1];
* the mixer adds per motor ``rpt = roll F_roll + pitch F_pitch + throttle F_throttle`` and
  ``yfl = yaw F_yaw + forward F_forward + lateral F_lateral`` over ArduSub's factor table; each
  group is divided by its largest magnitude when that exceeds 1; the output is
  ``clip(rpt + yfl, -1, 1)`` and the pulse ``1500 + 400 output`` (us).

:func:`manual_to_pwm` is that map; :class:`ThrusterScale` turns a wrench into stick values through
it: the per-thruster thrusts of least norm for tau, their outputs through the inverse thrust
curve, the stick values whose mixer outputs are closest to them (least squares), clipped to the
stick's range. The wrench the vehicle applies, ``applied``, is the forward map of the stick values
sent (the velocity-form MPC builds on it: its anti-windup). Axis order of the sticks is our
wrench's: X (x), Y (y), Z (z, down = below 500), K (t), M (s), N (r).
"""

from __future__ import annotations

import numpy as np

from auv_hil.model.thrusters import Thrusters

STICK = {"x": (-1000, 1000), "y": (-1000, 1000), "z": (0, 1000), "t": (-1000, 1000),
         "s": (-1000, 1000), "r": (-1000, 1000)}
PITCH_ROLL_COUNTS = 400.0      # s, t counts of a full pitch / roll input (measured)
DEFAULT_JS_GAIN = 0.5          # ArduSub's JS_GAIN_DEFAULT


def axis_inputs(axes: dict[str, int], gain: float) -> np.ndarray:
    """ArduSub's normalised inputs (roll, pitch, yaw, throttle, forward, lateral) of stick
    values ``axes`` (x, y, z, r, s, t) at joystick gain ``gain``, each clipped to [-1, 1]."""
    u = np.array([axes["t"] / PITCH_ROLL_COUNTS, axes["s"] / PITCH_ROLL_COUNTS,
                  gain * axes["r"] / 1000.0, gain * (axes["z"] - 500) / 500.0,
                  gain * axes["x"] / 1000.0, gain * axes["y"] / 1000.0])
    return np.clip(u, -1.0, 1.0)


def mix(factors: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Motor outputs in [-1, 1] of inputs u (roll, pitch, yaw, throttle, forward, lateral)
    through the factor table (n x 6), each group normalised when it saturates."""
    rpt = factors[:, [0, 1, 3]] @ u[[0, 1, 3]]
    yfl = factors[:, [2, 4, 5]] @ u[[2, 4, 5]]
    rpt = rpt / max(1.0, float(np.max(np.abs(rpt))))
    yfl = yfl / max(1.0, float(np.max(np.abs(yfl))))
    return np.clip(rpt + yfl, -1.0, 1.0)


def manual_to_pwm(thrusters: Thrusters, axes: dict[str, int], gain: float) -> np.ndarray:
    """The thruster PWM (us, integers) ArduSub outputs in MANUAL for stick values ``axes``."""
    out = mix(thrusters.factors, axis_inputs(axes, gain))
    return np.round(thrusters.pwm_neutral + thrusters.pwm_half_range * out)


class ThrusterScale:
    """Wrench <-> MANUAL_CONTROL through ArduSub's mixer and the vehicle's thrusters."""

    def __init__(self, thrusters: Thrusters, gain: float = DEFAULT_JS_GAIN) -> None:
        if not 0 < gain <= 1:
            raise ValueError(f"joystick gain must be in (0, 1], got {gain}")
        self.thrusters, self.gain = thrusters, gain
        self.A_pinv = np.linalg.pinv(thrusters.A)
        self.F_pinv = np.linalg.pinv(thrusters.factors)
        self.max_wrench = np.array([self.applied(self._full(i)) [i] for i in range(6)])

    def _full(self, axis: int) -> dict[str, int]:
        names = "xyztsr"
        axes = {"x": 0, "y": 0, "z": 500, "t": 0, "s": 0, "r": 0}
        axes[names[axis]] = 0 if axis == 2 else 1000   # Z: full down is z = 0
        return axes

    def applied(self, axes: dict[str, int]) -> np.ndarray:
        """The body wrench (N, N m) the vehicle applies for stick values ``axes``."""
        return self.thrusters.wrench(manual_to_pwm(self.thrusters, axes, self.gain))

    def to_manual(self, tau: np.ndarray) -> tuple[dict[str, int], np.ndarray]:
        """Stick values for the wrench tau, and a mask of the axes whose stick was clipped."""
        f = self.A_pinv @ np.asarray(tau, float)
        o = self.thrusters.output_of_thrust(f)
        u = self.F_pinv @ o          # roll, pitch, yaw, throttle, forward, lateral
        raw = {"x": 1000 * u[4] / self.gain, "y": 1000 * u[5] / self.gain,
               "z": 500 + 500 * u[3] / self.gain, "t": PITCH_ROLL_COUNTS * u[0],
               "s": PITCH_ROLL_COUNTS * u[1], "r": 1000 * u[2] / self.gain}
        lim_s = {"t": PITCH_ROLL_COUNTS, "s": PITCH_ROLL_COUNTS}
        axes, clipped = {}, []
        for k in "xyztsr":
            lo, hi = STICK[k]
            if k in lim_s:   # beyond +-400 the input is clipped by ArduSub: send at most that
                lo, hi = -lim_s[k], lim_s[k]
            v = int(round(raw[k]))
            clipped.append(v < lo or v > hi)
            axes[k] = min(max(v, lo), hi)
        return axes, np.array(clipped)
