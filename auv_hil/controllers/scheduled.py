"""MPC1 for a moving reference: the velocity form scheduled along the previewed motion, with the
feed-forward of the moves the model needs to follow it (``tuning.scheduling = "preview"``).

The paper's MPC1 freezes A_k at the measured velocity over the whole horizon (eq. 19). On a
reference that moves fast, the velocity over a 2 s horizon is far from nu_k (a heave of 0.3 m at
0.2 Hz turns from +0.37 to -0.37 m/s), and the frozen model mispredicts what a move does: the
quadratic damping's slope alone changes A's heave entry from 1.0 to 0.9 per period. Three changes
make the prediction follow the reference (measured: ``docs/tracking.md``):

* **Scheduling (S1).** The increment model of step j is the Jacobian (13J) at the velocity the
  reference previews for that step, shifted to the vehicle's own:
  A_j = A^J(nu_k + nubar_j - nubar_0), j = 0..N-1 (so A_0 = A_k^J), with H_k held.
* **The position update (S2).** The hull moves over a period by the period's mean velocity; with
  ``position_update = "trapezoid"`` the model moves y by H_k (nu_j + nu_{j+1}) / 2 instead of
  H_k nu_j (explicit Euler), which mispredicts an accelerating hull by a Ts^2 / 2 each period:
  y_{j+1} = y_j + dy_{j+1} + w H_k dnu_{j+1}, w = 1/2 (0: Euler).
* **Feed-forward (F1).** From the reference rows r_{k-1} .. r_{k+N+1}, the node velocities nubar_j
  (H_k^-1 (r_{j+1} - r_j), averaged over the two periods either side with the trapezoid) and
  their increments dnubar_j give the moves that make the model follow the rows,
  dtaubar_j = B^-1 (dnubar_{j+1} - A_j dnubar_j). The QP's variables become the corrections
  u_j = dtau_j - dtaubar_j (j < Nu), priced by R; after Nu the moves go on as dtaubar_j instead
  of being held. The terminal state is priced against the reference's own
  [dnubar_N; dybar_N; r_N], not against a reference at rest.

State [dnu; dy; y] (18) as ``mpc1``'s "integrated" output increment; the prediction is built by
propagating its sensitivities through the N steps (no matrix powers: A changes each step). Units:
body m/s, rad/s for nu; NED m, rad for y; N, N m for tau.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

FF_ROWS = 3
"""Reference rows the feed-forward needs besides the horizon's N: r_{k-1}, r_k before it and
r_{k+N+1} after it."""

POSITION_UPDATES = {"euler": 0.0, "trapezoid": 0.5}
"""w of (S2) per ``position_update``."""


class ScheduledPrediction(NamedTuple):
    """Y = free + G u over the horizon (N, 6 and 6N x 6Nu), the terminal state's
    xN = xN_free + GT u ([dnu; dy; y], 18 and 18 x 6Nu), and the feed-forward moves ff (N, 6;
    zeros without rows)."""

    free: np.ndarray
    G: np.ndarray
    xN: np.ndarray
    GT: np.ndarray
    ff: np.ndarray


def unwrap_diff(rows: np.ndarray) -> np.ndarray:
    """r_{j+1} - r_j of consecutive reference rows (n, 6), angles the short way round."""
    d = np.diff(rows, axis=0)
    d[:, 3:] -= 2.0 * np.pi * np.round(d[:, 3:] / (2.0 * np.pi))
    return d


def node_velocities(rows: np.ndarray, Hk: np.ndarray, w: float) -> np.ndarray:
    """nubar_{-1} .. nubar_N (N + 2, 6; body m/s, rad/s) from the rows r_{k-1} .. r_{k+N+1}
    (N + 3, 6): the mean velocity of each period (Euler, w = 0), or with the trapezoid (w > 0)
    the velocity at each row, the average of the two periods either side (the first
    extrapolated)."""
    m = np.linalg.solve(Hk, unwrap_diff(rows).T).T          # mean over [r_j, r_{j+1}], j=-1..N
    if not w:
        return m
    nodes = 0.5 * (m[:-1] + m[1:])                           # at r_0 .. r_N
    return np.vstack((2.0 * nodes[0] - nodes[1], nodes))


def scheduled_prediction(As: list[np.ndarray], B: np.ndarray, Hk: np.ndarray,
                         x0: np.ndarray, N: int, Nu: int, w: float,
                         nubar: np.ndarray | None) -> ScheduledPrediction:
    """The prediction of (S1)-(S2) with (F1) from x0 = [dnu_k; dy_k; y_k] (18) along A_0 ..
    A_{N-1} (``As``), fed forward along the node velocities ``nubar``; None: no feed-forward
    (moves from zero, held after Nu)."""
    nz = 6 * Nu
    S = np.zeros((18, 19 + nz))          # sensitivities to [x0 | ff response | u_0 .. u_{Nu-1}]
    S[:, 0] = x0
    ff = feedforward_moves(As, B, nubar, N)
    Y = np.empty((N, 6, 19 + nz))
    for j in range(N):
        dn, dy, y = S[:6], S[6:12], S[12:]
        dn_next = As[j] @ dn
        dn_next[:, 1] += B @ ff[j]
        if j < Nu:
            dn_next[:, 19 + 6 * j:25 + 6 * j] += B
        dy_next = dy + Hk @ dn
        y_next = y + dy_next + w * (Hk @ dn_next)
        S = np.vstack((dn_next, dy_next, y_next))
        Y[j] = y_next
    free = Y[:, :, 0] + Y[:, :, 1]
    G = Y[:, :, 19:].reshape(6 * N, nz)
    return ScheduledPrediction(free, G, S[:, 0] + S[:, 1], S[:, 19:], ff)


def feedforward_moves(As, B: np.ndarray, nubar: np.ndarray | None, N: int) -> np.ndarray:
    """dtaubar_j = B^-1 (dnubar_{j+1} - A_j dnubar_j), j = 0..N-1 (F1; N, 6; N, N m): zeros
    without node velocities."""
    if nubar is None:
        return np.zeros((N, 6))
    dnub = np.diff(nubar, axis=0)                            # dnubar_0 .. dnubar_N
    rhs = dnub[1:N + 1] - np.einsum("jab,jb->ja", np.asarray(As)[:N], dnub[:N])
    return np.linalg.solve(B, rhs.T).T


def terminal_target(rows: np.ndarray | None, nubar: np.ndarray | None, refs: np.ndarray,
                    Hk: np.ndarray, w: float) -> np.ndarray:
    """The reference's terminal state [dnubar_N; dybar_N; r_N] (18): with the rows, the
    increment and the Euler part of the last period's move; without, a reference that moves by
    its last step (dnubar 0, dybar r_N - r_{N-1})."""
    N = len(refs)
    if nubar is None:
        dyref = refs[-1] - refs[-2] if N > 1 else np.zeros(6)
        return np.concatenate((np.zeros(6), dyref, refs[-1]))
    dnN = nubar[N + 1] - nubar[N]                            # dnubar_N
    step = unwrap_diff(np.vstack((refs[-2], refs[-1])))[0] if N > 1 else np.zeros(6)
    return np.concatenate((dnN, step - w * (Hk @ dnN), refs[-1]))


def schedule(jac: Callable[[np.ndarray], np.ndarray], nu: np.ndarray,
             nubar: np.ndarray | None, N: int) -> list[np.ndarray]:
    """A_0 .. A_{N-1} of (S1): ``jac`` (13J at a velocity) at nu_k + nubar_j - nubar_0; without
    node velocities, A_k^J held (the paper's frozen model)."""
    A0 = jac(nu)
    if nubar is None:
        return [A0] * N
    base = nubar[1]                                           # nubar_0 (nubar[0] is r_{k-1}'s)
    return [A0] + [jac(nu + nubar[j + 1] - base) for j in range(1, N)]
