"""The link layer both services use: one MAVLink endpoint over one transport.

An :class:`Endpoint` owns the codec (with MAVLink 2 signing when a key is given), the transport
chosen by URL (wrapped by the seeded impairment), the tlog, an optional ground-station sender, the
1 Hz heartbeat and the counting of refused frames. What the messages mean is the profile's: the
plant's (``plant_sim.link``) and the bridge's (``bridge.autopilot``), native or ArduSub on each
side. Every counter here is written in one place: :meth:`Endpoint.receive`.

Under a flood the endpoint keeps the loop's cost bounded: it drains the socket in batches of at
most ``batch`` datagrams per call, refuses by a few byte reads (``auv_hil.link.screen``) before
any CRC or unpacking, and gives each source other than the confirmed peer a budget of frames per
second that may reach the parser (a token bucket): a peer that proved itself with a valid frame is
never limited, and the valid frames keep coming through while the invalid ones pour in.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from auv_hil.link.records import RateLimitedLog, Tlog
from auv_hil.link.screen import FrameScreen
from auv_hil.link.transport import open_transport
from auv_hil.link.transport.base import Transport, check_exposure
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.transport.udp import UdpSender
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.signing import load_key

HEARTBEAT_PERIOD_S = 1.0
BATCH = 64                    # datagrams per receive call at most
STRANGER_RATE = 200.0         # frames/s a source other than the peer may have parsed ...
STRANGER_BURST = 50.0         # ... with this burst
MAX_SOURCES = 1024            # source budgets kept at most (the table is cleared beyond)
MAX_BUSY_POLL_US = 20_000     # --busy-poll-us at most: a bound on the spin per wait


class RateMeter:
    """Events per second over whole one-second windows: the last window and the peak."""

    def __init__(self) -> None:
        self.total = 0
        self.last = 0.0
        self.peak = 0.0
        self._start = time.monotonic()
        self._n = 0

    def add(self, n: int = 1) -> None:
        self.total += n
        self._n += n
        self.roll()

    def roll(self) -> None:
        now = time.monotonic()
        if now - self._start >= 1.0:
            self.last = self._n / (now - self._start)
            self.peak = max(self.peak, self.last)
            self._start, self._n = now, 0


class _Budgets:
    """Token buckets per source address."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self.buckets: dict[object, list[float]] = {}

    def take(self, source: object) -> bool:
        now = time.monotonic()
        b = self.buckets.get(source)
        if b is None:
            if len(self.buckets) >= MAX_SOURCES:
                self.buckets.clear()
            b = self.buckets[source] = [self.burst, now]
        b[0] = min(self.burst, b[0] + (now - b[1]) * self.rate)
        b[1] = now
        if b[0] < 1.0:
            return False
        b[0] -= 1.0
        return True


@dataclass(kw_only=True)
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
    busy_poll_us: float = 0.0   # poll without sleeping this long before a blocking wait


class Endpoint:
    """One side of the link. Outgoing: :meth:`send`, :meth:`heartbeat`, :meth:`send_gcs`.
    Incoming: :meth:`receive` gives the messages of one datagram, refused frames counted in
    ``malformed`` (by kind in ``malformed_by_kind``) and ``bad_signature``."""

    def __init__(self, spec: EndpointSpec, screen: FrameScreen) -> None:
        check_exposure([spec.url, spec.gcs, spec.zenoh_connect], spec.signing_key is not None,
                       spec.insecure, spec.name)
        self.name = spec.name
        self.codec = Codec(spec.sysid, spec.compid)
        if spec.signing_key:
            self.codec.setup_signing(load_key(spec.signing_key))
        t = open_transport(spec.url, spec.side, spec.topic_sysid, spec.zenoh_connect,
                           polled=spec.busy_poll_us > 0)
        self.transport: Transport = (spec.impairment or Impairment()).wrap(t)
        self.gcs = UdpSender(spec.gcs) if spec.gcs else None
        self.tlog = Tlog(spec.tlog)
        self.warn = RateLimitedLog()
        self.screen = screen
        self.spin = spec.busy_poll_us / 1e6
        self.budgets = _Budgets(STRANGER_RATE, STRANGER_BURST)
        self.refused_rate = RateMeter()   # every frame refused, whatever the reason
        self.bad_signature = 0
        self.rate_limited = 0
        self.datagrams = 0
        self.gcs_sent = 0
        self._last_hb = -1e9

    @property
    def has_peer(self) -> bool:
        return self.transport.has_peer

    @property
    def malformed_by_kind(self) -> dict[str, int]:
        """Frames refused as malformed, by kind (the screen's and the parser's)."""
        out = dict(self.codec.bad_by_kind)
        for k, v in self.screen.refused.items():
            if k not in ("wrong_target", "wrong_source"):
                out[k] = out.get(k, 0) + v
        return out

    @property
    def malformed(self) -> int:
        return sum(self.malformed_by_kind.values())

    @property
    def wrong_target(self) -> int:
        """Well-framed commands for another system, refused before their CRC was checked."""
        return self.screen.refused.get("wrong_target", 0)

    @property
    def wrong_source(self) -> int:
        """Well-framed messages from a system we do not listen to."""
        return self.screen.refused.get("wrong_source", 0)

    def rates(self) -> dict[str, float]:
        """Refused frames per second: the last whole second and the peak."""
        self.refused_rate.roll()
        return {"refused_per_s": round(self.refused_rate.last, 1),
                "refused_per_s_peak": round(self.refused_rate.peak, 1)}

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
        """The valid messages of the datagrams waiting (at most ``BATCH``; the first waited for
        up to ``timeout`` s; empty on timeout). What is refused is counted and logged
        (rate-limited) here; a source whose frame verifies becomes the transport's peer. Where
        the transport stamps arrivals (``Transport.stamp_arrivals``), each message carries its
        datagram's as ``arrived`` (s, ``time.time()``'s clock)."""
        out: list[d.MAVLink_message] = []
        codec, screen = self.codec, self.screen
        refused0 = sum(screen.refused.values()) + codec.bad_frames + codec.bad_signatures
        limited0 = self.rate_limited
        batch = self.transport.recv_many(timeout, BATCH, self.spin)
        arrivals = self.transport.arrivals
        stamped = len(arrivals) == len(batch)
        for i, (data, source) in enumerate(batch):
            self.datagrams += 1
            self.tlog.write(data)
            frames = screen.frames(data)
            if not frames:
                continue
            peer = self.transport.is_peer(source)
            if not peer and not self.budgets.take(source):
                self.rate_limited += len(frames)
                continue
            msgs = codec.parse(frames[0] if len(frames) == 1 else b"".join(frames))
            if msgs:
                if not peer:
                    self.transport.confirm_peer(source)
                if stamped:
                    for m in msgs:
                        m.arrived = arrivals[i]
                out.extend(msgs)
        self.bad_signature = codec.bad_signatures
        refused = (sum(screen.refused.values()) + codec.bad_frames + codec.bad_signatures
                   - refused0)
        if refused or self.rate_limited != limited0:
            self.refused_rate.add(refused + self.rate_limited - limited0)
            self._log_refusals()
        return out

    def _log_refusals(self) -> None:
        if self.codec.bad_signatures:
            self.warn.warn("signature", f"{self.name}: {self.codec.bad_signatures} frame(s) "
                           "refused so far with a missing, wrong or replayed signature")
        if self.malformed:
            self.warn.warn("malformed", f"{self.name}: {self.malformed} malformed frame(s) "
                           f"dropped so far ({self.refused_rate.last:.0f}/s refused)")
        if self.rate_limited:
            self.warn.warn("flood", f"{self.name}: {self.rate_limited} frame(s) from sources "
                           f"other than the peer over their {STRANGER_RATE:.0f}/s budget")

    def close(self) -> None:
        self.transport.close()
        if self.gcs is not None:
            self.gcs.close()
        self.tlog.close()
