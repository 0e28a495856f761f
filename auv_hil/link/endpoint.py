"""The link layer both services use: one MAVLink endpoint over one transport.

An :class:`Endpoint` owns the codec (with MAVLink 2 signing when a key is given), the transport
chosen by URL (wrapped by the seeded impairment), the tlog, an optional ground-station sender, the
1 Hz heartbeat and the counting of refused frames. What the messages mean is the profile's: the
plant's (``plant_sim.link``) and the bridge's (``bridge.autopilot``), native or ArduSub on each
side. Every counter here is written in one place: :meth:`Endpoint.receive`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from auv_hil.link.transport import open_transport
from auv_hil.link.transport.base import Transport, check_exposure
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.transport.udp import UdpSender
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.signing import load_key
from auv_hil.service.runtime import RateLimitedLog, Tlog

HEARTBEAT_PERIOD_S = 1.0


@dataclass
class EndpointSpec:
    """Where and as whom an endpoint talks: ``side`` is "vehicle" (listens) or "controller"."""

    name: str                   # "plant" or "bridge": the prefix of its log lines
    url: str
    side: str
    sysid: int                  # our MAVLink identity
    compid: int
    topic_sysid: int            # the vehicle's system id (the Zenoh key of the link)
    zenoh_connect: str | None = None
    signing_key: str | None = None
    insecure: bool = False
    impairment: Impairment | None = None
    tlog: str | None = None
    gcs: str | None = None      # udp://HOST:PORT of a ground station, or None


class Endpoint:
    """One side of the link. Outgoing: :meth:`send`, :meth:`heartbeat`, :meth:`send_gcs`.
    Incoming: :meth:`receive` gives the messages of one datagram, refused frames counted in
    ``malformed`` (by kind in ``malformed_by_kind``) and ``bad_signature``."""

    def __init__(self, spec: EndpointSpec) -> None:
        check_exposure([spec.url, spec.gcs, spec.zenoh_connect], spec.signing_key is not None,
                       spec.insecure, spec.name)
        self.name = spec.name
        self.codec = Codec(spec.sysid, spec.compid)
        if spec.signing_key:
            self.codec.setup_signing(load_key(spec.signing_key))
        t = open_transport(spec.url, spec.side, spec.topic_sysid, spec.zenoh_connect)
        self.transport: Transport = (spec.impairment or Impairment()).wrap(t)
        self.gcs = UdpSender(spec.gcs) if spec.gcs else None
        self.tlog = Tlog(spec.tlog)
        self.warn = RateLimitedLog()
        self.malformed = 0
        self.bad_signature = 0
        self.gcs_sent = 0
        self._last_hb = -1e9

    @property
    def has_peer(self) -> bool:
        return self.transport.has_peer

    @property
    def malformed_by_kind(self) -> dict[str, int]:
        return dict(self.codec.bad_by_kind)

    # -- outgoing -----------------------------------------------------------------------------
    def send_frame(self, frame: bytes) -> None:
        """Send an already packed frame to the peer (and record it)."""
        self.tlog.write(frame)
        self.transport.send(frame)

    def send(self, m: d.MAVLink_message, gcs_too: bool = False) -> bytes:
        """Pack and send one message to the peer (and to the ground station with ``gcs_too``);
        returns the frame."""
        frame = self.codec.pack(m)
        self.send_frame(frame)
        if gcs_too:
            self._to_gcs(frame)
        return frame

    def send_gcs(self, msgs: Sequence[d.MAVLink_message]) -> None:
        """Messages for the ground station only (nothing if there is none)."""
        if self.gcs is None:
            return
        for m in msgs:
            frame = self.codec.pack(m)
            self.tlog.write(frame)
            self._to_gcs(frame)

    def _to_gcs(self, frame: bytes) -> None:
        if self.gcs is not None:
            self.gcs.send(frame)
            self.gcs_sent += 1

    def heartbeat(self, make: Callable[[], d.MAVLink_message], gcs_too: bool = False) -> None:
        """Send ``make()`` if the last heartbeat went out a period (1 s) ago or more."""
        now = time.monotonic()
        if now - self._last_hb >= HEARTBEAT_PERIOD_S:
            self.send(make(), gcs_too)
            self._last_hb = now

    # -- incoming -----------------------------------------------------------------------------
    def receive(self, timeout: float) -> list[d.MAVLink_message]:
        """Wait up to ``timeout`` s for one datagram; its valid messages (empty on timeout).
        Frames that fail to parse or to verify are counted and logged (rate-limited) here."""
        data = self.transport.recv(timeout)
        if data is None:
            return []
        self.tlog.write(data)
        codec = self.codec
        before, before_sig = codec.bad_frames, codec.bad_signatures
        msgs = codec.parse(data)
        bad_sig = codec.bad_signatures - before_sig
        if bad_sig:
            self.bad_signature += bad_sig
            self.warn.warn("signature", f"{self.name}: refused {bad_sig} frame(s) with a "
                           "missing, wrong or replayed signature")
        bad = codec.bad_frames - before
        if bad:
            self.malformed += bad
            self.warn.warn("malformed", f"{self.name}: dropped {bad} malformed frame(s)")
        return msgs

    def close(self) -> None:
        self.transport.close()
        if self.gcs is not None:
            self.gcs.close()
        self.tlog.close()
