"""Tunings that follow their vehicle: a preset tuned on one vehicle at one control period,
carried over to another vehicle and period (``tuning.VEHICLE_SCALED`` names which presets, and
where each was tuned).

With the reference vehicle's rigid-body inertia M_RB,ref (tuned at control period Ts_ref), for
a vehicle of rigid-body inertia M_RB (Fossen 2011, eq. 3.44: diag m, m, m, Ix, Iy, Iz about the
body origin) at control period Ts:

* the move weights, per axis i (the cost trades Q e^2 over N outputs against R dtau^2 over Nu
  moves; the move that changes the acceleration by one m/s^2 is M_ii times larger)::

      R_i = R_ref,i * (M_RB,ref,ii / M_RB,ii)^2                            (S1)

  and no factor of Ts: with N and Nu fixed, a given motion's moves shrink as Ts (dtau ~ Ts) and
  its output errors over the horizon of N Ts shrink as Ts too, so both terms scale by Ts^2 and
  their balance does not depend on Ts. (Measured through the firmware on the BlueROV2 at Ts
  0.02 s: R with a further (Ts_ref / Ts)^2 docked 15-20 mm off ArduSub's own estimate, one
  test's run 20.008 mm, against 12 mm without it);
* the wrench limits, per axis i, in proportion to what the thrusters can give on that axis,
  c_i = T_max sum_j |A_ij| (N, N m; ``auv_hil.model.thrusters``, A the thruster allocation)::

      tau_max,i = tau_max,ref,i * c_i / c_ref,i                          (S2)

  (a vehicle or reference without ``[thrusters]`` keeps the reference's limits);
* Q, the horizons, the terminal weight and the approach are the reference's.

Only the rigid body enters (S1): the campaigns that vary the controller's added mass or damping
(``offline.campaign``: mismatch) must not move the weights. For the reference vehicle every
ratio is x / x = 1.0 exactly, and the tuning comes back unchanged, bit for bit.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from auv_hil.controllers.tuning import Limits, MPCTuning
from auv_hil.errors import ConfigError
from auv_hil.model.dynamics import Model
from auv_hil.model.vehicle import Vehicle, load_vehicle


def thrust_capacity(veh: Vehicle) -> np.ndarray | None:
    """c_i = T_max sum_j |A_ij| (N, N m) per axis [X Y Z K M N] of the vehicle's thrusters,
    each axis alone; None without ``[thrusters]``."""
    th = veh.thrusters
    if th is None:
        return None
    return th.max_thrust * np.abs(th.A).sum(axis=1)


@lru_cache(maxsize=8)
def _reference(name: str) -> tuple[np.ndarray, np.ndarray | None]:
    veh = load_vehicle(name)
    return np.diag(Model.from_vehicle(veh).M_RB).copy(), thrust_capacity(veh)


def _six(v) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, float), (6,)).copy()


def scale_tuning(tuning: MPCTuning, model: Model, Ts: float, ref_vehicle: str,
                 ref_Ts: float) -> MPCTuning:
    """``tuning`` (made for ``ref_vehicle`` at ``ref_Ts`` s) for ``model``'s vehicle at Ts (s):
    eqs. (S1) and (S2) of the module docstring. The reference vehicle gets ``tuning`` itself
    (at any Ts: neither equation has a factor of it; the period is checked)."""
    if not Ts > 0:
        raise ConfigError(f"control period Ts must be > 0 s, got {Ts}")
    m_ref, c_ref = _reference(ref_vehicle)
    m = np.diag(model.M_RB)
    if np.array_equal(m, m_ref) and np.array_equal(
            thrust_capacity(model.vehicle), c_ref):
        return tuning
    R = _six(tuning.R) * (m_ref / m) ** 2
    lim = tuning.limits
    c = thrust_capacity(model.vehicle)
    if lim.tau_max is not None and c is not None and c_ref is not None:
        lim = Limits(tau_max=tuple(float(v) for v in _six(lim.tau_max) * c / c_ref),
                     dtau_max=lim.dtau_max)
    return tuning.with_(R=tuple(float(v) for v in R), limits=lim)
