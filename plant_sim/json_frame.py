"""One ArduPilot JSON physics frame, compiled end to end (numba): the servo packet's bytes in,
the reply's bytes out, one call from the service's loop.

At 1200 frames per second of vehicle time and a speed-up of 20, the plant has about 20 us of
wall time per frame beside the firmware's own. Done from Python, the parts cost (median on the
development VM): the thruster map 25 us (numpy on 8 values), the reply's text 10 us, the check of
16 pulses 6 us, the header 6 us, the RK4 step and the sensors 8 us. Here they are one compiled
call:

* :func:`decode`: the header and the pulses of a servo packet (``plant_sim.json_protocol``'s
  layout), with the same checks as ``parse_servo`` and ``check_pwm``; a packet that fails any
  returns its status and the service asks the Python parser why (the refusal's kind and text);
* :func:`wrench`: PWM -> per-thruster thrust -> body wrench tau = A f (N, N m), ArduSub's curve
  (``auv_hil.model.thrusters.Thrusters``: o = (pwm - neutral) / half range clipped to [-1, 1],
  0 in the dead band and for a pulse of 0; thrust T_max o|o| or T_max o);
* :func:`advance`: n steps of the one RK4 (``auv_hil.model.compiled.rk4_quat_steps``, paper eqs.
  1-2) and the sensors of the last (``plant_sim.json_kernel.sensors``), counting the time the
  hull is above ``broach_z``;
* :func:`encode`: the reply line of ``json_protocol.encode_reply``, written into a byte buffer:
  the timestamp in whole microseconds (exact from the frame count and rate), every other value
  as C's ``%.9g`` (9 significant digits, trailing zeros dropped, an exponent below 1e-4 and
  from 1e9); the digits are those of printf except, rarely, the last one where the double lies
  within an ulp of a rounding tie (1e-9 relative: the firmware reads float32).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv_hil.model.compiled import rk4_quat_steps
from plant_sim.json_kernel import sensors

OK, SHORT, MAGIC, LENGTH, RATE, PWM_RANGE = 0, 1, 2, 3, 4, 5
KINDS = ("ok", "short", "magic", "length", "rate", "pwm_range")   # BadPacket's kinds
MAGIC_16, MAGIC_32, PWM_MAX = 18458, 29569, 2200      # as plant_sim.json_protocol
REPLY_BYTES = 512
# the reply's fixed text between its values (json_protocol._REPLY)
_PARTS = [b'{"timestamp":', b',"imu":{"gyro":[', b',', b',', b'],"accel_body":[', b',', b',',
          b']},"position":[', b',', b',', b'],"velocity":[', b',', b',', b'],"quaternion":[',
          b',', b',', b',', b']}\n']


def _parts() -> tuple[np.ndarray, np.ndarray]:
    text = b"".join(_PARTS)
    ends = np.cumsum([len(p) for p in _PARTS])
    return np.frombuffer(text, np.uint8).copy(), np.concatenate(([0], ends)).astype(np.int64)


PART_TEXT, PART_START = _parts()


@njit(cache=True)
def decode(data, n_thr, lo, hi, pwm):
    """(status, frame_rate, frame_count) of the servo packet ``data`` (bytes); its first
    ``len(pwm)`` pulses (us) into ``pwm``. status OK, or the first check that failed."""
    nb = len(data)
    if nb < 8:
        return SHORT, np.int64(0), np.int64(0)
    magic = np.int64(data[0]) | (np.int64(data[1]) << 8)
    rate = np.int64(data[2]) | (np.int64(data[3]) << 8)
    fc = (np.int64(data[4]) | (np.int64(data[5]) << 8) | (np.int64(data[6]) << 16)
          | (np.int64(data[7]) << 24))
    if magic == MAGIC_16:
        n = 16
    elif magic == MAGIC_32:
        n = 32
    else:
        return MAGIC, rate, fc
    if nb != 8 + 2 * n:
        return (SHORT if nb < 8 + 2 * n else LENGTH), rate, fc
    if rate == 0:
        return RATE, rate, fc
    for i in range(n):
        v = np.int64(data[8 + 2 * i]) | (np.int64(data[9 + 2 * i]) << 8)
        if (i < n_thr and v != 0 and not lo <= v <= hi) or v > PWM_MAX:
            return PWM_RANGE, rate, fc
        if i < len(pwm):
            pwm[i] = v
    return OK, rate, fc


@njit(cache=True)
def wrench(pwm, A, neutral, half, deadband, t_max, quadratic, tau):
    """tau = A f(pwm) (N, N m) of one pulse per thruster (module docstring)."""
    n = A.shape[1]
    f = np.empty(n)
    for j in range(n):
        p = float(pwm[j])
        if p == 0.0 or abs(p - neutral) < deadband:
            f[j] = 0.0
        else:
            o = min(max((p - neutral) / half, -1.0), 1.0)
            f[j] = t_max * (o * abs(o) if quadratic else o)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * f[j]
        tau[i] = acc


@njit(cache=True)
def advance(p, c, s, tau, t0, dt, steps, broach_z, s_out, sens):
    """``steps`` RK4 steps of dt (s) from s (scenario time t0, s) into ``s_out``, the sensors
    of the last into ``sens``; returns (steps completed, s of them with the CB above
    ``broach_z``). Stops at a non-finite state (``s_out`` the last finite one)."""
    s0 = s.copy()
    s1 = np.empty(13)
    surfaced = 0
    for i in range(steps):
        if rk4_quat_steps(p, c, s0, tau, t0 + i * dt, dt, 1, s1) != 1:
            s_out[:] = s0
            return i, surfaced
        sensors(s0, s1, dt, sens)
        if s1[2] < broach_z:
            surfaced += 1
        s0[:] = s1
    s_out[:] = s0
    return steps, surfaced


@njit(cache=True)
def _put_int(buf, k, v):
    """The decimal digits of v >= 0 at buf[k:]; the index after them."""
    digits = np.empty(20, np.uint8)
    n = 0
    while True:
        digits[n] = 48 + v % 10
        v //= 10
        n += 1
        if v == 0:
            break
    for i in range(n):
        buf[k + i] = digits[n - 1 - i]
    return k + n


@njit(cache=True)
def _put_g9(buf, k, x):
    """x as C's "%.9g" at buf[k:] (module docstring); the index after it."""
    if x != x:
        buf[k], buf[k + 1], buf[k + 2] = 110, 97, 110      # "nan"
        return k + 3
    if x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0):
        buf[k] = 45   # '-'
        k += 1
        x = -x
    if x == 0.0:
        buf[k] = 48
        return k + 1
    if math.isinf(x):
        buf[k], buf[k + 1], buf[k + 2] = 105, 110, 102     # "inf"
        return k + 3
    e = int(math.floor(math.log10(x)))
    m = 0
    for _ in range(3):          # e from log10 may be off by one at a power of ten
        sh = 8 - e
        v = x * 10.0 ** sh if sh >= 0 else x / 10.0 ** (-sh)
        m = int(math.floor(v + 0.5))
        if m - v == 0.5 and m % 2 == 1:   # a tie on the double: printf rounds to even
            m -= 1
        if m >= 1000000000:
            e += 1
        elif m < 100000000:
            e -= 1
        else:
            break
    digits = np.empty(9, np.uint8)
    for i in range(9):
        digits[8 - i] = 48 + m % 10
        m //= 10
    last = 8
    while last > 0 and digits[last] == 48:
        last -= 1
    if e < -4 or e >= 9:
        buf[k] = digits[0]
        k += 1
        if last > 0:
            buf[k] = 46
            k += 1
            for i in range(1, last + 1):
                buf[k] = digits[i]
                k += 1
        buf[k] = 101   # 'e'
        buf[k + 1] = 45 if e < 0 else 43
        k += 2
        ae = abs(e)
        if ae < 10:
            buf[k] = 48
            k += 1
        return _put_int(buf, k, ae)
    if e < 0:
        buf[k] = 48
        buf[k + 1] = 46
        k += 2
        for _ in range(-e - 1):
            buf[k] = 48
            k += 1
        for i in range(last + 1):
            buf[k] = digits[i]
            k += 1
        return k
    for i in range(e + 1):
        buf[k] = digits[i]
        k += 1
    if last > e:
        buf[k] = 46
        k += 1
        for i in range(e + 1, last + 1):
            buf[k] = digits[i]
            k += 1
    return k


@njit(cache=True)
def _put_part(buf, k, i, text, start):
    for j in range(start[i], start[i + 1]):
        buf[k] = text[j]
        k += 1
    return k


@njit(cache=True)
def encode(fc, rate, sens, pos, text, start, buf):
    """The reply of frame ``fc`` at ``rate`` (Hz) into ``buf``: its length (bytes)."""
    k = _put_part(buf, 0, 0, text, start)
    us = (np.int64(fc) * 1000000 + rate // 2) // rate
    k = _put_int(buf, k, us // 1000000)
    buf[k] = 46
    k += 1
    frac = us % 1000000
    for d in range(5, -1, -1):
        buf[k + d] = 48 + frac % 10
        frac //= 10
    k += 6
    vals = (sens[0], sens[1], sens[2], sens[3], sens[4], sens[5], pos[0], pos[1], pos[2],
            sens[6], sens[7], sens[8], sens[9], sens[10], sens[11], sens[12])
    for i in range(16):
        k = _put_part(buf, k, i + 1, text, start)
        k = _put_g9(buf, k, vals[i])
    return _put_part(buf, k, 17, text, start)


@njit(cache=True)
def serve(fc, rate, steps, pwm, thr, A, p, c, s, t0, broach_z, home, s_out, sens, tau, text,
          start, buf):
    """A whole frame after its packet was decoded: ``wrench`` of ``pwm`` (``thr`` = [neutral,
    half range, dead band, T_max, quadratic] of the thrusters) into ``tau``, ``advance`` by
    ``steps`` frames of 1/rate s from s (scenario time t0) into ``s_out`` and ``sens``, and the
    reply (``encode``) with the position moved to the firmware's NED by ``home`` (m), never
    above the surface, into ``buf``. Returns (steps completed, of them surfaced, reply bytes;
    0 bytes when a step was not finite)."""
    wrench(pwm, A, thr[0], thr[1], thr[2], thr[3], thr[4] != 0.0, tau)
    done, surfaced = advance(p, c, s, tau, t0, 1.0 / rate, steps, broach_z, s_out, sens)
    if done != steps:
        return done, surfaced, 0
    pos = np.empty(3)
    for i in range(3):
        pos[i] = s_out[i] + home[i]
    pos[2] = max(pos[2], 0.0)   # the pressure sensor at the surface: 1 atm, never less
    return done, surfaced, encode(fc, rate, sens, pos, text, start, buf)
