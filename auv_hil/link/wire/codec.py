"""MAVLink 2 codec: framing, CRC, sequence numbers and signing are pymavlink's (generated dialect).

``Codec.pack(msg)`` returns the bytes of one frame; ``Codec.parse(data)`` returns the messages in
a datagram and counts what could not be parsed. The message helpers in ``messages.py`` build and
read the project's messages; nothing here knows about sockets.
"""

from __future__ import annotations

from auv_hil.link.wire import dialect
from auv_hil.link.wire.signing import now_timestamp


class _Sink:
    """File-like target for pymavlink's ``MAVLink.send``: keeps the last packed frame."""

    def __init__(self) -> None:
        self.buf = b""

    def write(self, data: bytes) -> None:
        self.buf = bytes(data)


class Codec:
    """One MAVLink endpoint identity (system id, component id) with a robust parser."""

    def __init__(self, sysid: int, compid: int) -> None:
        if not (1 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError(f"bad MAVLink ids: system {sysid}, component {compid}")
        self._sink = _Sink()
        self.mav = dialect.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.sysid, self.compid = sysid, compid
        self.bad_frames = 0
        self.bad_signatures = 0
        self.bad_by_kind: dict[str, int] = {}

    def setup_signing(self, key: bytes, link_id: int = 0) -> None:
        """Sign everything we send with ``key`` and accept only correctly signed frames with a
        timestamp newer than the last one of their stream (replays are refused)."""
        sg = self.mav.signing
        sg.secret_key = key
        sg.link_id = link_id
        sg.sign_outgoing = True
        sg.allow_unsigned_callback = None
        sg.timestamp = now_timestamp()

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    def pack(self, msg: dialect.MAVLink_message) -> bytes:
        """Frame one message (MAVLink 2; signed if signing is set up)."""
        if self.signing:  # timestamps follow the clock and never repeat
            sg = self.mav.signing
            sg.timestamp = max(sg.timestamp + 1, now_timestamp())
        self.mav.send(msg)
        return self._sink.buf

    def _bad(self, kind: str) -> None:
        self.bad_frames += 1
        self.bad_by_kind[kind] = self.bad_by_kind.get(kind, 0) + 1

    def _reset_parser(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = dialect.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def parse(self, data: bytes) -> list[dialect.MAVLink_message]:
        """Messages found in one datagram; frames with a bad CRC, length or id, and a truncated
        frame at the end, are counted in ``bad_frames`` and dropped. Each datagram is parsed on
        its own (a MAVLink frame never spans UDP datagrams or Zenoh samples), so a truncated
        datagram cannot swallow the next one. Never raises on input."""
        out = []
        self._reset_parser()
        if self.signing:  # a new stream may be at most a minute behind our clock
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, now_timestamp())
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 -- hostile input must never escape the parser
            self._bad("parser_error")
            self._reset_parser()
            return out
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    self.bad_signatures += 1
                else:
                    self._bad(_reason_kind(reason))
            elif kind.startswith("UNKNOWN_"):   # framing read, but no such message id
                self._bad("unknown_id")
            else:
                out.append(m)
        if self.mav.buf_len() > 0:  # an incomplete frame left over
            self._bad("truncated")
        return out


def _reason_kind(reason: str) -> str:
    """Counter name for a pymavlink parse error."""
    r = reason.lower()
    for key, kind in (("crc", "bad_crc"), ("length", "bad_length"), ("prefix", "bad_prefix"),
                      ("incompat", "bad_flags"), ("header", "bad_header"),
                      ("payload", "bad_payload"), ("needs", "bad_payload")):
        if key in r:
            return kind
    return "other"
