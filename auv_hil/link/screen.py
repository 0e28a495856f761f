"""Cheap screening of incoming datagrams, before any CRC check or unpacking.

A flood of garbage must cost the loop far less than a control period, so each frame of a datagram
is judged first on what a few byte reads tell (MAVLink 2, frame layout of the MAVLink 2 spec):

=========  ==========================================================  =================
bytes      check                                                       refused as
=========  ==========================================================  =================
0          the MAVLink 2 magic 0xFD                                    ``bad_prefix``
1, 2       payload length and the signed flag give the frame length;   ``truncated``,
           it fits the datagram and the message's maximum payload      ``bad_length``
5          the sender's system id, where only one system may talk      ``wrong_source``
7-9        the message id is in the dialect                            ``unknown_id``
7-9        ... and is one this endpoint takes                          (ignored)
payload    a command's target system (read at its wire offset; a       ``wrong_target``
           truncated payload means 0, broadcast)
=========  ==========================================================  =================

Only the frames that pass go to the codec, which checks the CRC and the signature. What is
refused here is counted by kind, as the codec counts what it refuses.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterable

from auv_hil.link.wire import dialect as d

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CHECKSUM_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01


def field_offset(cls: type, field: str) -> int:
    """Byte offset of ``field`` in the MAVLink 2 payload of message class ``cls`` (wire order:
    fields sorted by type size, as pymavlink's ``ordered_fieldnames``)."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))
    i = cls.ordered_fieldnames.index(field)
    return struct.calcsize("<" + "".join(n + c for n, c in tokens[:i]))


class FrameScreen:
    """Splits a datagram into the frames worth parsing.

    ``wanted``: the message ids this endpoint takes (others are ignored without a count).
    ``targets``: per message id, the payload offset of its ``target_system`` byte; such a frame
    must name one of ``our_ids`` (or 0). ``source``: if set, the only system id accepted."""

    def __init__(self, wanted: Iterable[int], targets: dict[int, int] | None = None,
                 our_ids: Iterable[int] = (), source: int | None = None) -> None:
        self.wanted = frozenset(wanted)
        self.targets = dict(targets or {})
        self.our_ids = frozenset((0, *our_ids))
        self.source = source
        self.max_len = {i: cls.unpacker.size for i, cls in d.mavlink_map.items()}
        self.refused: dict[str, int] = {}
        self.ignored = 0

    def _refuse(self, kind: str) -> None:
        self.refused[kind] = self.refused.get(kind, 0) + 1

    def frames(self, data: bytes) -> list[bytes]:
        """The frames of ``data`` that pass; each refusal is counted once, and the rest of a
        datagram whose framing is lost is refused with it (a frame never spans datagrams)."""
        out: list[bytes] = []
        i, n = 0, len(data)
        while i < n:
            if data[i] != MAGIC_V2:
                self._refuse("bad_prefix")
                break
            if n - i < HEADER_LEN + CHECKSUM_LEN:
                self._refuse("truncated")
                break
            plen = data[i + 1]
            end = i + HEADER_LEN + plen + CHECKSUM_LEN + (
                SIGNATURE_LEN if data[i + 2] & IFLAG_SIGNED else 0)
            if end > n:
                self._refuse("truncated")
                break
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            frame = data[i:end]
            i = end
            if msgid not in self.max_len:
                self._refuse("unknown_id")
            elif plen > self.max_len[msgid]:
                self._refuse("bad_length")
            elif msgid not in self.wanted:
                self.ignored += 1
            elif self.source is not None and frame[5] != self.source:
                self._refuse("wrong_source")
            elif msgid in self.targets and self._target(frame, plen, msgid) not in self.our_ids:
                self._refuse("wrong_target")
            else:
                out.append(frame)
        return out

    def _target(self, frame: bytes, plen: int, msgid: int) -> int:
        off = self.targets[msgid]
        return frame[HEADER_LEN + off] if off < plen else 0
