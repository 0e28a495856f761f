"""Controller tunings (paper Table 1 defaults) and the named presets users select by name."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np


def diag6(v: float | tuple[float, ...]) -> np.ndarray:
    """A 6x6 diagonal weight from a scalar or a 6-tuple."""
    a = np.broadcast_to(np.asarray(v, float), (6,))
    return np.diag(a)


@dataclass(frozen=True)
class Limits:
    """Optional QP constraints beyond the paper (off by default).

    ``tau_max``: symmetric per-axis wrench limit [X Y Z K M N] (N, N m);
    ``dtau_max``: symmetric per-axis limit on the change of wrench per control period.
    """

    tau_max: tuple[float, ...] | None = None
    dtau_max: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ApproachSettings:
    """The approach planned in front of the MPC (``auv_hil.controllers.approach``).

    ``speed``, ``accel``: per-axis limits of the planned reference [x y z phi theta psi]
    (m/s, rad/s; m/s^2, rad/s^2), a scalar for all six; ``preview``: give the MPC the plan over
    its horizon (else the plan at t, held over the horizon as the paper holds ybar_k)."""

    speed: float | tuple[float, ...] = (0.4, 0.4, 0.4, 0.2, 0.2, 0.2)
    accel: float | tuple[float, ...] = (0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
    preview: bool = True

    def with_(self, **kw) -> ApproachSettings:
        return replace(self, **kw)


@dataclass(frozen=True)
class MPCTuning:
    """Weights and horizons of one predictive controller.

    ``Q``: output weight (scalar or 6 diagonal entries); ``R``: input-move weight; ``P``:
    ``"dare"`` for the state-dependent DARE terminal weight, or a scalar multiple of I on the output
    error; ``N``/``Nu``: prediction / control horizon; ``theta_max``: pitch output bound (rad);
    ``qp``: QP backend; MPC2-only: ``kf_q``/``kf_r`` Kalman process/measurement covariance scale,
    ``kf_measure`` ``pose`` (eq. 11: the filter sees eta) or ``full`` (all 12 INS channels);
    MPC1-only: ``output_increment`` ``held`` (eq. 19: dy constant over the horizon) or
    ``integrated`` (dy integrates the predicted velocity increments; see ``mpc1``), ``dy_from``
    ``position`` (eq. 16: dy_k = y_k - y_{k-1}) or ``velocity`` (dy_k = H_k nu_{k-1}),
    ``velocity_model`` ``factored`` (eq. 13's A_k) or ``jacobian`` (its linearisation, 13J);
    ``scheduling`` ``frozen`` (eq. 19: A_k over the whole horizon) or ``preview`` (A_j along the
    previewed velocities, ``auv_hil.controllers.scheduled`` S1), and with ``preview`` only:
    ``position_update`` ``euler`` or ``trapezoid`` (S2) and ``feedforward`` (F1: the moves the
    model needs to follow the preview, carried on past Nu);
    ``approach``: an approach planned in front of the MPC (None: the target is used as given,
    as in the paper).
    """

    N: int = 20
    Nu: int = 2
    Q: float | tuple[float, ...] = 1000.0
    R: float | tuple[float, ...] = 2e-3
    P: str | float = "dare"
    theta_max: float = math.pi / 2 - 0.01
    qp: str = "daqp"
    limits: Limits = field(default_factory=Limits)
    kf_q: float = 100.0
    kf_r: float = 1000.0
    kf_measure: str = "pose"
    output_increment: str = "held"
    dy_from: str = "position"
    velocity_model: str = "factored"
    scheduling: str = "frozen"
    position_update: str = "euler"
    feedforward: bool = False
    approach: ApproachSettings | None = None

    def with_(self, **kw) -> MPCTuning:
        return replace(self, **kw)


@dataclass(frozen=True)
class PIDTuning:
    """The DP PID benchmark (``auv_hil.controllers.pid``): ``bandwidth`` w (rad/s) of every
    axis, ``zeta`` the damping ratio, ``ki_ratio`` with Ki = ki_ratio w^3; ``limits`` the wrench
    limits (those of ``mpc1-robust``); ``approach`` the planner and follower in front of it (no
    preview: a PID has no horizon)."""

    bandwidth: float = 6.0
    zeta: float = 1.0
    ki_ratio: float = 0.1
    limits: Limits = field(default_factory=lambda: Limits(
        tau_max=(800.0, 800.0, 800.0, 300.0, 300.0, 300.0)))
    approach: ApproachSettings | None = field(
        default_factory=lambda: ApproachSettings(preview=False))

    def with_(self, **kw) -> PIDTuning:
        return replace(self, **kw)


# Paper Table 1.
MPC1_PAPER = MPCTuning(N=20, Nu=2, Q=1000.0, R=2e-3, P="dare")
MPC3_PAPER = MPCTuning(N=20, Nu=2, Q=1.0, R=20.0, P="dare")
# MPC2: Table 1 lists Q as "(1, 1, 1)"; our reading is documented in mpc2.py.
MPC2_PAPER = MPCTuning(N=20, Nu=2, Q=1000.0, R=2e-3, P=1e5)

# MPC1 for a real vehicle: docks from anywhere in the envelope (docs/robustness.md has the
# ablation). The paper's algorithm with
# - the approach planned from the measured pose (rate and acceleration limits, ApproachSettings)
#   and previewed over the horizon, instead of the step;
# - the output increment integrated over the horizon (eq. 19 holds it constant, which predicts a
#   wrench move's effect on the output in proportion to i instead of i^2), measured from the
#   velocity, dy_k = H_k nu_{k-1} (one velocity sample's noise, not a difference of positions);
# - the velocity increment moved by the Jacobian of the velocity update (13J, auv_hil.model.lpv)
#   instead of eq. (13)'s factored A_k, whose sway-to-roll term made it push up to 700 N in sway
#   following a fast heave (docs/tracking.md);
# - for a moving reference, the horizon scheduled along the preview, the trapezoid position
#   update and the feed-forward of the moves the model needs (auv_hil.controllers.scheduled,
#   S1-S2, F1): with A_k frozen over 2 s and Euler's position update the model mispredicted a
#   fast heave, and the moves it needed were priced by R as corrections (docs/tracking.md);
# - move weights set per axis for one bandwidth, R_i = r / M_ii^2 with r = 10 (M_ii = 204 kg,
#   428 kg, 428 kg, 275 kg m^2, 275 kg m^2), rounded; roll, with 7.1 kg m^2 of inertia, keeps
#   R = 0.2 (100x the paper's), the weight that holds under the bridge's delay prediction.
#   r was 20 until the preview was scheduled (S1-S2, F1); with it, r = 10 keeps the strongest,
#   fastest-turning currents of the envelope inside 5 mm (docs/envelope.md) at the price of
#   a third more wrench noise per step under the realistic INS and a delay margin of 40 ms
#   instead of 50 ms (docs/robustness.md);
# - the wrench kept inside +-800 N / +-300 N m as QP constraints, well inside the plant's
#   absurd-wrench guard (2000 N / 1000 N m), so that a large error saturates the command
#   instead of having it refused.
MPC1_ROBUST = MPC1_PAPER.with_(R=(2.5e-4, 5e-5, 5e-5, 0.2, 1.25e-4, 1.25e-4),
                           limits=Limits(tau_max=(800.0, 800.0, 800.0, 300.0, 300.0, 300.0)),
                           output_increment="integrated", dy_from="velocity",
                           velocity_model="jacobian", scheduling="preview",
                           position_update="trapezoid", feedforward=True,
                           approach=ApproachSettings())
# The benchmarks with the same approach in front of them (planned reference and its preview),
# for a fair comparison over the envelope; their own tuning is the paper's.
MPC2_APPROACH = MPC2_PAPER.with_(approach=ApproachSettings())
MPC3_APPROACH = MPC3_PAPER.with_(approach=ApproachSettings())

# Presets whose weights and limits follow the vehicle and the control period
# (auv_hil.controllers.scaling, eqs. S1-S2): name -> (the vehicle and the Ts it was tuned on).
# mpc1-robust is given above as tuned on the Naminow-D at Ts = 0.1 s (max-current), and there
# it is used exactly as written.
VEHICLE_SCALED: dict[str, tuple[str, float]] = {"mpc1-robust": ("naminow-d", 0.1)}

PRESETS: dict[str, tuple[str, MPCTuning | PIDTuning]] = {
    "mpc1": ("mpc1", MPC1_PAPER),
    "mpc1-robust": ("mpc1", MPC1_ROBUST),
    "mpc2": ("mpc2", MPC2_PAPER),
    "mpc3": ("mpc3", MPC3_PAPER),
    "mpc2-approach": ("mpc2", MPC2_APPROACH),
    "mpc3-approach": ("mpc3", MPC3_APPROACH),
    "pid-dp": ("pid", PIDTuning()),
}
"""Named controller configurations: name -> (algorithm, tuning)."""
