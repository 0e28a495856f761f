"""The ArduSub link: body wrench <-> MANUAL_CONTROL, and the state from ArduSub's telemetry.

Wrench to MANUAL_CONTROL (#69), per axis scaled by a configured maximum wrench
``w_max = [X Y Z K M N]_max`` (N, N m), body frame FRD:

=====  ===============================  =================================================
axis   field                            mapping (rounded to the nearest integer)
=====  ===============================  =================================================
X      ``x`` in [-1000, 1000]           x = 1000 X / X_max
Y      ``y`` in [-1000, 1000]           y = 1000 Y / Y_max
Z      ``z`` in [0, 1000], 500 neutral  z = 500 - 500 Z / Z_max (ArduSub: z > 500 ascends,
                                        and +Z is down in FRD)
K      ``t`` (roll, extension bit 1)    t = 1000 K / K_max
M      ``s`` (pitch, extension bit 0)   s = 1000 M / M_max
N      ``r`` in [-1000, 1000]           r = 1000 N / N_max (r > 0 turns to starboard)
=====  ===============================  =================================================

A component beyond its maximum (by more than 1e-6 relative) is clipped to it; the axes clipped
are returned so the caller can count and flag saturation. The quantisation step is X_max/1000
(Z_max/500 for heave): a round trip wrench -> MANUAL_CONTROL -> wrench is exact to half a step
per axis.

The state carried by ArduSub's telemetry (ATTITUDE + LOCAL_POSITION_NED), which needs the
kinematics, is ``auv_hil.link.ardusub``: this module is the wire format only.
"""

from __future__ import annotations

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.link.wire import dialect as d

AXES = "XYZKMN"
EXT_PITCH_ROLL = 0b11          # enabled_extensions: s (bit 0) and t (bit 1) carry data
ARDUSUB_MODE_MANUAL = 19       # ArduSub custom_mode of MANUAL (pilot input to the mixer)
ARDUSUB_MODE_GUIDED = 4        # ArduSub custom_mode of GUIDED (its own position controller)
GUIDED_CONTROLLER = "ardusub-guided"   # the bridge's --controller that lets GUIDED fly
# SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw used; velocity, acceleration and
# yaw rate ignored (bits 3-5, 6-8, 11)
TARGET_POS_YAW = 0b0000_1001_1111_1000
DEFAULT_MANUAL_MAX = (800.0, 800.0, 800.0, 300.0, 300.0, 300.0)


def check_scale(w_max) -> None:
    """ConfigError unless the MANUAL_CONTROL scale is 6 values > 0."""
    if len(w_max) != 6 or any(not v > 0 for v in w_max):
        raise ConfigError("manual_max_wrench needs 6 values > 0 [X Y Z K M N]")


def wrench_to_manual(tau: np.ndarray, w_max: np.ndarray) -> tuple[dict[str, int], np.ndarray]:
    """MANUAL_CONTROL axis values of tau, and a boolean mask of the axes that were clipped."""
    tau = np.asarray(tau, float)
    w_max = np.asarray(w_max, float)
    u = tau / w_max
    # beyond full deflection by more than a solver's tolerance: a controller limited to exactly
    # w_max (mpc1-robust's QP rows) sits on the bound without being clipped
    clipped = np.abs(u) > 1.0 + 1e-6
    u = np.clip(u, -1.0, 1.0)
    axes = {"x": round(1000 * u[0]), "y": round(1000 * u[1]), "z": round(500 - 500 * u[2]),
            "t": round(1000 * u[3]), "s": round(1000 * u[4]), "r": round(1000 * u[5])}
    return axes, clipped


def manual_to_wrench(m, w_max: np.ndarray) -> np.ndarray:
    """Body wrench of a MANUAL_CONTROL message (an axis marked invalid, INT16_MAX, or a pitch/roll
    extension not enabled, gives zero on that axis). Not clipped: check :func:`manual_error`."""
    w_max = np.asarray(w_max, float)

    def axis(v: int, scale: float, centre: float = 0.0) -> float:
        return 0.0 if v == 32767 else (v - centre) / scale

    ext = int(getattr(m, "enabled_extensions", 0) or 0)
    u = np.array([axis(m.x, 1000), axis(m.y, 1000), -axis(m.z, 500, 500),
                  axis(m.t, 1000) if ext & 0b10 else 0.0,
                  axis(m.s, 1000) if ext & 0b01 else 0.0, axis(m.r, 1000)])
    return u * w_max


def manual_error(m) -> str | None:
    """Why a MANUAL_CONTROL is out of its documented ranges, or None if it is not."""
    for name, lo, hi in (("x", -1000, 1000), ("y", -1000, 1000), ("z", 0, 1000),
                         ("r", -1000, 1000), ("s", -1000, 1000), ("t", -1000, 1000)):
        v = int(getattr(m, name))
        if v != 32767 and not lo <= v <= hi:
            return f"MANUAL_CONTROL {name} = {v} outside [{lo}, {hi}]"
    return None


def manual_control(target: int, axes: dict[str, int]) -> d.MAVLink_manual_control_message:
    """MANUAL_CONTROL with all six axes (pitch and roll through the extension fields)."""
    return d.MAVLink_manual_control_message(target, axes["x"], axes["y"], axes["z"], axes["r"],
                                            0, 0, EXT_PITCH_ROLL, axes["s"], axes["t"])


def position_target(target_system: int, t_boot_ms: int, pos_ned, yaw: float):
    """SET_POSITION_TARGET_LOCAL_NED (#84) of a fixed target: ``pos_ned`` (m, the vehicle's
    local NED frame: relative to its EKF origin) and ``yaw`` (rad), MAV_FRAME_LOCAL_NED, as a
    ground station sends it to GUIDED."""
    return d.MAVLink_set_position_target_local_ned_message(
        int(t_boot_ms) & 0xFFFFFFFF, target_system, 1, d.MAV_FRAME_LOCAL_NED, TARGET_POS_YAW,
        *(float(v) for v in pos_ned), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(yaw), 0.0)
