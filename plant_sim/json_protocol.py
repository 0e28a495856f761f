"""ArduPilot's JSON physics interface on the wire (SITL ``--model JSON``): the servo packet the
firmware sends each physics frame, and the one-line JSON state the physics answers with.

Servo packet, little-endian: ``uint16 magic, uint16 frame_rate (Hz), uint32 frame_count,
uint16 pwm[16]`` (40 bytes, magic 18458) or ``pwm[32]`` (72 bytes, magic 29569). A frame_count
that goes backwards means the firmware restarted; the same one again is a re-send (our reply was
lost or late).

Reply: one JSON object ending in a newline, without spaces after the separators (SITL's parser
refuses ``": "``): ``timestamp`` (s, physics time), ``imu.gyro`` (rad/s, body), ``imu.accel_body``
(m/s^2, specific force, body), ``position`` (m, NED from home), ``velocity`` (m/s, NED),
``quaternion`` ([w, x, y, z], body to NED).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

MAGIC_16 = 18458
MAGIC_32 = 29569
_HEAD = struct.Struct("<HHI")
_LAYOUT = {MAGIC_16: (16, struct.Struct("<16H")), MAGIC_32: (32, struct.Struct("<32H"))}
PWM_MAX = 2200        # us: a pulse beyond this (or a thruster's below its range) is refused


class ServoPacket(NamedTuple):
    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


class BadPacket(Exception):
    """A datagram that is not a servo packet we can use; ``kind`` names the counter."""

    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind


def parse_servo(data: bytes) -> ServoPacket:
    """The servo packet in ``data``; :class:`BadPacket` ("short", "magic", "length", "rate") if
    it is not one. The PWM range is the thrusters' business (:func:`check_pwm`)."""
    if len(data) < _HEAD.size:
        raise BadPacket("short", f"{len(data)}-byte datagram: shorter than a servo header")
    magic, rate, count = _HEAD.unpack_from(data)
    if magic not in _LAYOUT:
        raise BadPacket("magic", f"magic {magic} is neither {MAGIC_16} nor {MAGIC_32}")
    n, body = _LAYOUT[magic]
    if len(data) != _HEAD.size + body.size:
        raise BadPacket("short" if len(data) < _HEAD.size + body.size else "length",
                        f"{len(data)}-byte servo packet with magic {magic}: expected "
                        f"{_HEAD.size + body.size}")
    if rate == 0:
        raise BadPacket("rate", "frame_rate 0")
    return ServoPacket(rate, count, body.unpack_from(data, _HEAD.size))


def check_pwm(pkt: ServoPacket, n: int, lo: float, hi: float) -> None:
    """:class:`BadPacket` ("pwm_range") unless each of the first ``n`` pulses (the thrusters')
    is 0 (no pulse: the firmware sends 0 until it drives its outputs, about 6 s after boot) or in
    [lo, hi] us, and no pulse exceeds PWM_MAX."""
    for i, v in enumerate(pkt.pwm):
        if (i < n and v != 0 and not lo <= v <= hi) or v > PWM_MAX:
            raise BadPacket("pwm_range", f"frame {pkt.frame_count}: channel {i + 1} at {v} us "
                            f"is outside [{lo:g}, {hi:g}] us")


def encode_servo(frame_rate: int, frame_count: int, pwm, magic: int = MAGIC_16) -> bytes:
    """A servo packet as SITL sends it (for tests and tools)."""
    n, body = _LAYOUT[magic]
    vals = list(pwm) + [0] * (n - len(pwm))
    return _HEAD.pack(magic, frame_rate, frame_count) + body.pack(*vals[:n])


_REPLY = ('{"timestamp":%.6f,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
          '"position":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],'
          '"quaternion":[%.9g,%.9g,%.9g,%.9g]}\n')


def encode_reply(timestamp: float, sens, position) -> bytes:
    """The JSON state line of physics time ``timestamp`` (s), the sensors ``sens`` of
    ``plant_sim.json_kernel`` (gyro, specific force, NED velocity, quaternion) and the NED
    position (m)."""
    s = sens
    return (_REPLY % (timestamp, s[0], s[1], s[2], s[3], s[4], s[5], position[0], position[1],
                      position[2], s[6], s[7], s[8], s[9], s[10], s[11], s[12])).encode()
