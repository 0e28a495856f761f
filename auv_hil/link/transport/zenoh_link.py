"""Eclipse Zenoh transport (peer mode): raw MAVLink 2 frames on ``auv/<sysid>/mavlink/state``
(vehicle -> controller) and ``auv/<sysid>/mavlink/cmd`` (controller -> vehicle).

The vehicle side listens on tcp/HOST:PORT, the controller side connects to it; multicast
scouting is off, so nothing leaves loopback unless configured. ``zenoh_connect`` (e.g.
``tcp/10.0.0.2:7447``) instead joins an existing Zenoh router, as a multi-host deployment does.
Received samples land in a queue from Zenoh's callback thread; ``recv`` blocks on that queue.
In peer mode both ends are ours, so they use Zenoh's low-latency unicast transport (no batching
pipeline: a shorter round trip, figures in docs/performance.md); through a router (client mode)
the default transport is kept, as the router's is unknown.
"""

from __future__ import annotations

import json
import queue
import threading
import time

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.link.transport.base import Transport

POLL_SPIN_S = 0.02    # polled mode: spin at most this long per wait by default ...
POLL_NAP_S = 0.0005   # ... then nap this long between polls


def key(sysid: int, stream: str) -> str:
    """Key expression of one direction for one vehicle."""
    return f"auv/{sysid}/mavlink/{stream}"


def zenoh_config(mode: str, listen: list[str], connect: list[str], lowlatency: bool = False):
    """A zenoh.Config with multicast scouting off and the given endpoints. ``lowlatency``: Zenoh's
    low-latency unicast transport (no batching pipeline, QoS off); both ends must use it."""
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    if lowlatency:
        c.insert_json5("transport/unicast/lowlatency", "true")
        c.insert_json5("transport/unicast/qos/enabled", "false")
    return c


class ZenohTransport(Transport):
    def __init__(self, host: str, port: int, side: str, sysid: int,
                 zenoh_connect: str | None = None, polled: bool = False) -> None:
        import zenoh

        self.url = f"zenoh://{host}:{port}"
        endpoint = f"tcp/{host}:{port}"
        if zenoh_connect:
            cfg = zenoh_config("client", [], [zenoh_connect])
        elif side == "vehicle":
            cfg = zenoh_config("peer", [endpoint], [], lowlatency=True)
        else:
            cfg = zenoh_config("peer", [], [endpoint], lowlatency=True)
        try:
            self.session = zenoh.open(cfg)
        except Exception as exc:  # noqa: BLE001 -- zenoh raises its own ZError
            raise ConfigError(f"{self.url}: cannot open Zenoh session: {exc}") from None
        out, inn = ("state", "cmd") if side == "vehicle" else ("cmd", "state")
        self._q: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._closed = False
        self.pub = self.session.declare_publisher(
            key(sysid, out), express=True, congestion_control=zenoh.CongestionControl.DROP)
        if polled:   # Zenoh's own FIFO channel, filled without Python: try_recv polls it
            self.sub = self.session.declare_subscriber(key(sysid, inn))
        else:        # a callback into a queue that recv can wait on with a timeout
            self.sub = self.session.declare_subscriber(
                key(sysid, inn), lambda s: self._q.put(s.payload.to_bytes()))
        self.polled = polled

    def send(self, data: bytes) -> bool:
        try:
            self.pub.put(data)
            return True
        except Exception:  # noqa: BLE001 -- a closed session drops the frame
            return False

    def recv(self, timeout: float | None) -> bytes | None:
        """The next sample's payload, or None after ``timeout`` s; ServiceError once closed."""
        if self._closed:
            raise ServiceError(f"{self.url}: receive on a closed session")
        if self.polled:
            return self._poll(timeout, POLL_SPIN_S)
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def _poll(self, timeout: float | None, spin: float) -> bytes | None:
        """Polled mode: spin on Zenoh's channel (no Python thread is involved in delivery, so
        spinning takes nothing from it) for up to ``spin`` s of the wait, then nap between
        polls until ``timeout``, so a long timeout does not burn its whole length."""
        start = time.monotonic()
        end = start + (1e9 if timeout is None else max(timeout, 0.0))
        while True:
            sample = self.sub.try_recv()
            if sample is not None:
                return sample.payload.to_bytes()
            now = time.monotonic()
            if now >= end:
                return None
            if now - start > spin:
                time.sleep(min(POLL_NAP_S, end - now))

    def recv_many(self, timeout: float | None, limit: int,
                  spin: float = 0.0) -> list[tuple[bytes, object]]:
        if not self.polled:
            return super().recv_many(timeout, limit, spin)
        if self._closed:
            raise ServiceError(f"{self.url}: receive on a closed session")
        first = self._poll(timeout, spin or POLL_SPIN_S)
        out: list[tuple[bytes, object]] = []
        while first is not None:
            out.append((first, None))
            if len(out) >= limit:
                break
            sample = self.sub.try_recv()
            first = None if sample is None else sample.payload.to_bytes()
        return out

    def close(self, timeout: float = 2.0) -> None:
        """Close the session, waiting at most ``timeout`` s: a session whose router just went
        away can block in close, and a service must still exit promptly on SIGTERM."""
        self._closed = True

        def _close() -> None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
        t = threading.Thread(target=_close, name="zenoh-close", daemon=True)
        t.start()
        t.join(timeout)


def run_router(listen: str, stop) -> None:
    """A Zenoh router on ``listen`` (e.g. ``tcp/127.0.0.1:7447``) until ``stop`` is set."""
    import zenoh
    session = zenoh.open(zenoh_config("router", [listen], []))
    try:
        while not stop:
            stop.event.wait(0.5)
    finally:
        session.close()
