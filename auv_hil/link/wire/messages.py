"""Build and read the auv-hil messages (pure functions of arrays; no sockets, no clocks).

Vehicle -> controller: ODOMETRY (#331) with frame_id LOCAL_NED (pose = eta) and child_frame_id
BODY_FRD (twist = nu), covariances from the INS noise model, time_usec from the simulation clock;
HEARTBEAT (MAV_TYPE_SUBMARINE); for ground stations ATTITUDE_QUATERNION and LOCAL_POSITION_NED.
Controller -> vehicle: AUV_WRENCH (#50000, project dialect) with body-frame [X Y Z K M N] in SI.

Everything crosses the wire as float32; :func:`state_on_wire` and :func:`wrench_on_wire` give the
exact values a receiver decodes, so the in-process loop can model the link's precision.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from auv_hil.link.wire import dialect as d
from auv_hil.model.kinematics import euler2q, q2euler

WRENCH_FALLBACK = d.AUV_WRENCH_FLAGS_FALLBACK
WRENCH_SATURATED = d.AUV_WRENCH_FLAGS_SATURATED
WRENCH_FAILSAFE = d.AUV_WRENCH_FLAGS_FAILSAFE
_DIAG21 = (0, 6, 11, 15, 18, 20)  # diagonal of a 6x6 upper triangle stored row-major


def _f32(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).astype(np.float32).astype(np.float64)


def covariance21(sigma6: np.ndarray) -> list[float]:
    """Row-major upper triangle of diag(sigma^2) (21 floats)."""
    c = [0.0] * 21
    for i, s in zip(_DIAG21, sigma6, strict=True):
        c[i] = float(s) ** 2
    return c


def odometry(t_usec: int, eta: np.ndarray, nu: np.ndarray, sigma: np.ndarray,
             reset_counter: int = 0) -> d.MAVLink_odometry_message:
    """ODOMETRY carrying eta (NED) and nu (body FRD) with the INS covariances."""
    q = euler2q(*eta[3:6])
    return d.MAVLink_odometry_message(
        int(t_usec), d.MAV_FRAME_LOCAL_NED, d.MAV_FRAME_BODY_FRD, float(eta[0]), float(eta[1]),
        float(eta[2]), [float(v) for v in q], float(nu[0]), float(nu[1]), float(nu[2]),
        float(nu[3]), float(nu[4]), float(nu[5]), covariance21(sigma[:6]),
        covariance21(sigma[6:]), reset_counter & 0xFF, d.MAV_ESTIMATOR_TYPE_NAIVE, 100)


class State(NamedTuple):
    """A decoded vehicle state: time (us), eta (NED), nu (body FRD), reset counter."""

    t_usec: int
    eta: np.ndarray
    nu: np.ndarray
    reset_counter: int


def read_odometry(m) -> State:
    """Decode ODOMETRY into a :class:`State`; ValueError if frames or values are wrong."""
    if m.frame_id != d.MAV_FRAME_LOCAL_NED or m.child_frame_id != d.MAV_FRAME_BODY_FRD:
        raise ValueError(f"ODOMETRY frames {m.frame_id}/{m.child_frame_id}, expected "
                         "LOCAL_NED/BODY_FRD")
    vals = [m.x, m.y, m.z, *m.q, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed]
    if not all(math.isfinite(v) for v in vals):
        raise ValueError("ODOMETRY has non-finite fields")
    eta = np.concatenate(([m.x, m.y, m.z], _euler_of(m.q)))
    nu = np.array([m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
    return State(int(m.time_usec), eta, nu, int(m.reset_counter))


def state_on_wire(eta: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a receiver decodes from ODOMETRY of (eta, nu): float32 fields, attitude through the
    float32 quaternion. Used by the in-process loop to model the link exactly."""
    q = _f32(euler2q(*eta[3:6]))
    return np.concatenate((_f32(eta[:3]), _euler_of(q))), _f32(nu)


def wrench(t_usec: int, frame: int, tau: np.ndarray, flags: int, target_system: int,
           target_component: int) -> d.MAVLink_auv_wrench_message:
    """AUV_WRENCH for the body-frame wrench tau = [X Y Z K M N] (N, N m)."""
    return d.MAVLink_auv_wrench_message(int(t_usec), int(frame) & 0xFFFFFFFF,
                                        *(float(v) for v in tau), int(flags), target_system,
                                        target_component)


def read_wrench(m) -> np.ndarray:
    """tau of an AUV_WRENCH as float64 (may be non-finite: the caller validates)."""
    return np.array([m.fx, m.fy, m.fz, m.mx, m.my, m.mz], dtype=float)


def wrench_on_wire(tau: np.ndarray) -> np.ndarray:
    """tau as the vehicle decodes it (float32)."""
    return _f32(tau)


def heartbeat(mav_type: int) -> d.MAVLink_heartbeat_message:
    """A HEARTBEAT of the given MAV_TYPE (SUBMARINE for the vehicle, ONBOARD_CONTROLLER ...)."""
    return d.MAVLink_heartbeat_message(mav_type, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                       d.MAV_STATE_ACTIVE, 3)


def gcs_messages(t_boot_ms: int, eta: np.ndarray, nu: np.ndarray, R: np.ndarray) -> list:
    """ATTITUDE_QUATERNION and LOCAL_POSITION_NED for ground stations (NED velocity = R nu)."""
    q = euler2q(*eta[3:6])
    v = R @ nu[:3]
    return [d.MAVLink_attitude_quaternion_message(int(t_boot_ms), *(float(x) for x in q),
                                                  float(nu[3]), float(nu[4]), float(nu[5]),
                                                  [0.0, 0.0, 0.0, 0.0]),
            d.MAVLink_local_position_ned_message(int(t_boot_ms), float(eta[0]), float(eta[1]),
                                                 float(eta[2]), float(v[0]), float(v[1]),
                                                 float(v[2]))]


def _euler_of(q) -> np.ndarray:
    """zyx Euler angles of a quaternion [w, x, y, z] as it comes off the wire (float32, so not
    quite unit: normalised first); ValueError naming it if it is not a rotation."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"not a valid quaternion: {list(q)!r}")
    return q2euler((w / n, x / n, y / n, z / n))
