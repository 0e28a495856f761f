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
    ``integrated`` (dy integrates the predicted velocity increments; see ``mpc1``);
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
    approach: ApproachSettings | None = None

    def with_(self, **kw) -> MPCTuning:
        return replace(self, **kw)


# Paper Table 1.
MPC1_PAPER = MPCTuning(N=20, Nu=2, Q=1000.0, R=2e-3, P="dare")
MPC3_PAPER = MPCTuning(N=20, Nu=2, Q=1.0, R=20.0, P="dare")
# MPC2: Table 1 lists Q as "(1, 1, 1)"; our reading is documented in mpc2.py.
MPC2_PAPER = MPCTuning(N=20, Nu=2, Q=1000.0, R=2e-3, P=1e5)

# MPC1 for links with delay: the moments' move weights scaled up (roll 100x, pitch and yaw 10x)
# to the vehicle's small rotational inertia (7.1 kg m^2 in roll). At the paper's R = 2e-3 I the
# loop loses stability with one physics step (10 ms) of unmodelled delay; this tuning holds with
# the bridge's delay predictor under a +-10 ms error in the delay, at the same no-current x RMSE.
# It also keeps its wrench inside +-800 N / +-300 N m as QP constraints, well inside the plant's
# absurd-wrench guard (2000 N / 1000 N m), so that a large error (a restart after failsafe, a
# fresh start away from the target) saturates the command instead of having it refused.
MPC1_ROBUST = MPC1_PAPER.with_(R=(2e-3, 2e-3, 2e-3, 0.2, 0.02, 0.02),
                           limits=Limits(tau_max=(800.0, 800.0, 800.0, 300.0, 300.0, 300.0)))

PRESETS: dict[str, tuple[str, MPCTuning]] = {
    "mpc1": ("mpc1", MPC1_PAPER),
    "mpc1-robust": ("mpc1", MPC1_ROBUST),
    "mpc2": ("mpc2", MPC2_PAPER),
    "mpc3": ("mpc3", MPC3_PAPER),
}
"""Named controller configurations: name -> (algorithm, tuning)."""
