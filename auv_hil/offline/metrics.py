"""What a run is judged by: errors with wrapped angles, RMSE, final and peak error, peak attitude,
the time to settle on the target, and whether (and why) the run diverged.

A run is the true state x (n+1 x 12: NED m, zyx Euler rad; body m/s, rad/s) and the reference
eta_ref (n+1 x 6) at the control instants t (s). Errors are x - eta_ref, with the three angle
errors wrapped to (-pi, pi]: a full roll is an error of 0, not 6283 mrad.

Divergence is judged against the target the vehicle is settling to. The reference is
piecewise constant; each piece ("segment") starts at a reference step, with the vehicle at a
distance d from the new target. The first instant of

* **numerical**: the plant could not integrate the state any further (non-finite; the run
  ends there, ``RunLog.failure``);
* **roll-over**: the hull's tilt (the angle between its z axis and the NED down axis,
  cos(tilt) = cos(phi) cos(theta)) exceeds ``ROLLOVER_TILT_RAD`` = pi/2: on its side or beyond;
* **runaway**: the vehicle is more than ``RUNAWAY_M`` farther from the target of its segment
  than it was when that target was set, |p - p_ref| > d + ``RUNAWAY_M``: overshoot and a
  steady offset under current (MPC3) fit inside it, moving away from the target does not;

* **broached**: the hull came up through the sea surface (its CB shallower than ``broach_z``,
  the CB's depth at which the hull's top reaches the water) while the target was under water
  (a hull that starts at the surface has not broached by staying there);

names the reason. A step of any size is never a divergence by itself, and a run that settles
with an offset is not divergent: its final error says so.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.model.kinematics import wrap

AXES = ("x_mm", "y_mm", "z_mm", "phi_mrad", "theta_mrad", "psi_mrad")
_SCALE = 1000.0  # m -> mm, rad -> mrad

ROLLOVER_TILT_RAD = math.pi / 2
RUNAWAY_M = 2.0
SETTLE_POS_M = 0.05
SETTLE_ATT_RAD = 0.005
REASONS = ("numerical", "roll-over", "broached", "runaway")


def errors(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """x[:, :6] - ref with the angle errors wrapped to (-pi, pi] (m, rad)."""
    e = np.asarray(x, float)[:, :6] - np.asarray(ref, float)
    e[:, 3:] = wrap(e[:, 3:])
    return e


def segments(ref: np.ndarray) -> list[int]:
    """Indices where a piece of the piecewise-constant reference starts (0 first)."""
    ref = np.asarray(ref, float)
    steps = np.flatnonzero(np.any(ref[1:] != ref[:-1], axis=1)) + 1
    return [0, *steps.tolist()]


def tilt(x: np.ndarray) -> np.ndarray:
    """Angle (rad) between the body z axis and NED down, from the Euler angles of x."""
    x = np.asarray(x, float)
    return np.arccos(np.clip(np.cos(x[:, 3]) * np.cos(x[:, 4]), -1.0, 1.0))


def divergence(t: np.ndarray, x: np.ndarray, ref: np.ndarray, failed: bool = False,
               broach_z: float = -math.inf) -> tuple[str | None, float | None]:
    """(reason, time s) of the first divergence of the run by the rules of this module, or
    (None, None). ``failed``: the run ended early on a numerical failure of the plant (at its
    last instant). ``broach_z``: NED z (m) of the CB above which the hull is out of the water
    (-inf: no surface). Rows of x that are not finite were not recorded (a plant never records
    a non-finite state: it raises first) and are left out."""
    t, x, ref = np.asarray(t, float), np.asarray(x, float), np.asarray(ref, float)
    ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(ref), axis=1)
    t, x, ref = t[ok], x[ok], ref[ok]
    first: dict[str, int] = {}
    if failed:
        first["numerical"] = len(t) - 1
    over = tilt(x) > ROLLOVER_TILT_RAD
    if over.any():
        first["roll-over"] = int(np.argmax(over))
    k = broached_at(x, ref, broach_z)
    if k is not None:
        first["broached"] = k
    starts = segments(ref)
    for j, k0 in enumerate(starts):
        k1 = starts[j + 1] if j + 1 < len(starts) else len(t)
        dist = np.linalg.norm(x[k0:k1, :3] - ref[k0:k1, :3], axis=1)
        away = dist > dist[0] + RUNAWAY_M
        if away.any():
            first["runaway"] = k0 + int(np.argmax(away))
            break
    if not first:
        return None, None
    reason = min(first, key=lambda r: (first[r], REASONS.index(r)))
    return reason, float(t[first[reason]])


def broached_at(x: np.ndarray, ref: np.ndarray, broach_z: float) -> int | None:
    """The first instant the hull came up through the surface (its CB shallower than
    ``broach_z``, NED z m) while the target was under water, or None; rows not finite are
    skipped."""
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    ok = np.flatnonzero(np.isfinite(x[:, 2]) & np.isfinite(ref[:, 2]))
    out = x[ok, 2] < broach_z
    came_up = out[1:] & ~out[:-1] & (ref[ok[1:], 2] >= broach_z)
    return int(ok[1 + int(np.argmax(came_up))]) if came_up.any() else None


def settle_time(t: np.ndarray, x: np.ndarray, ref: np.ndarray) -> float | None:
    """Seconds from the last reference step until the vehicle is within ``SETTLE_POS_M`` of the
    target position (Euclidean) and ``SETTLE_ATT_RAD`` of each target angle, and stays there to
    the end of the run; None if it is not there at the end."""
    e = errors(x, ref)
    k0 = segments(ref)[-1]
    inside = ((np.linalg.norm(e[k0:, :3], axis=1) <= SETTLE_POS_M)
              & (np.abs(e[k0:, 3:]).max(axis=1) <= SETTLE_ATT_RAD))
    if not inside[-1]:
        return None
    out = np.flatnonzero(~inside)
    k = k0 + (int(out[-1]) + 1 if out.size else 0)
    return float(t[k] - t[k0])


def _axes(v: np.ndarray) -> dict[str, float]:
    return {k: float(a) for k, a in zip(AXES, v, strict=True)}


def metrics(log, final_window_s: float = 5.0) -> dict:
    """The judgement of one run (a ``closed_loop.RunLog``; its ``failure`` marks a run ended
    by the plant). Keys:

    * ``rmse``: RMSE of output minus reference over the run (mm, mrad; paper Table 2);
    * ``final_error``: mean |error| over the last ``final_window_s`` s;
    * ``peak_error``: max |error| over the run;
    * ``peak_attitude``: max |phi|, max |theta| and max tilt over the run (rad);
    * ``settle_s``: :func:`settle_time`;
    * ``diverged``, ``divergence_reason``, ``diverged_at_s``: :func:`divergence` (with the
      log's ``broach_z``, if it has one);
    * ``surface_s``: the time the hull spent breaking the surface (the log's, else 0).

    Angle errors wrapped; the six error dicts have the keys ``AXES``."""
    t, x, ref = np.asarray(log.t, float), np.asarray(log.x, float), np.asarray(log.ref, float)
    failed = getattr(log, "failure", None) is not None
    ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(ref), axis=1)
    reason, at = divergence(t, x, ref, failed, getattr(log, "broach_z", -math.inf))
    t, x, ref = t[ok], x[ok], ref[ok]
    e = errors(x, ref) * _SCALE
    tail = t >= t[-1] - final_window_s - 1e-9
    return {"rmse": _axes(np.sqrt(np.mean(e ** 2, axis=0))),
            "final_error": _axes(np.mean(np.abs(e[tail]), axis=0)),
            "peak_error": _axes(np.abs(e).max(axis=0)),
            "peak_attitude": {"roll_rad": float(np.abs(x[:, 3]).max()),
                              "pitch_rad": float(np.abs(x[:, 4]).max()),
                              "tilt_rad": float(tilt(x).max())},
            "settle_s": None if failed else settle_time(t, x, ref),
            "diverged": reason is not None, "divergence_reason": reason,
            "diverged_at_s": at, "surface_s": float(getattr(log, "surface_s", 0.0))}
