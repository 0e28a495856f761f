"""Transport interface and the URL factory."""

from __future__ import annotations

import ipaddress
import time
from abc import ABC, abstractmethod
from urllib.parse import urlsplit

from auv_hil.errors import ConfigError

SIDES = ("vehicle", "controller")


class Transport(ABC):
    """A bidirectional datagram link. ``vehicle`` side listens, ``controller`` side connects."""

    url: str = ""
    arrivals: list[float] = []
    """When each datagram of the last :meth:`recv_many` arrived (s, CLOCK_REALTIME, as
    ``time.time()``), where the transport knows (:meth:`stamp_arrivals`); else empty."""

    def stamp_arrivals(self) -> bool:
        """Have each datagram stamped when it arrived, not when it is read (``arrivals``);
        False where this transport cannot (Zenoh; an impaired link, whose delivery is delayed
        on purpose after the socket's arrival)."""
        return False

    @abstractmethod
    def send(self, data: bytes) -> bool:
        """Send one datagram; False if it could not go out (no peer yet, link down)."""

    @abstractmethod
    def recv(self, timeout: float | None) -> bytes | None:
        """Next datagram, or None after ``timeout`` seconds."""

    @abstractmethod
    def close(self) -> None: ...

    def recv_many(self, timeout: float | None, limit: int,
                  spin: float = 0.0) -> list[tuple[bytes, object]]:
        """Up to ``limit`` datagrams with their source (None where the transport has no
        addresses): the first waits up to ``timeout`` s, the rest only if already there. With
        ``spin`` > 0 the first wait polls without sleeping for up to ``spin`` s (busy-poll)."""
        out: list[tuple[bytes, object]] = []
        deadline = time.monotonic() + min(spin, timeout if timeout is not None else spin)
        data = None
        while spin > 0 and data is None and time.monotonic() < deadline:
            data = self.recv(0.0)
            if data is None:
                time.sleep(0)   # hand the GIL to the thread that fills the queue (Zenoh's)
        if data is None:
            rest = None if timeout is None else max(0.0, timeout - spin) if spin else timeout
            data = self.recv(rest)
        while data is not None:
            out.append((data, None))
            if len(out) >= limit:
                break
            data = self.recv(0.0)
        return out

    def confirm_peer(self, source: object) -> None:  # noqa: B027 -- optional, no-op here
        """``source`` sent a valid frame: a listening transport answers it from now on."""

    def is_peer(self, source: object) -> bool:
        """Whether ``source`` is the confirmed peer (always, where there are no addresses)."""
        return True

    @property
    def has_peer(self) -> bool:
        return True


def parse_url(url: str) -> tuple[str, str, int]:
    """(scheme, host, port) of ``udp://HOST:PORT`` or ``zenoh://HOST:PORT``."""
    parts = urlsplit(url)
    if parts.scheme not in ("udp", "zenoh"):
        raise ConfigError(f"transport URL {url!r}: scheme must be udp:// or zenoh://")
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ConfigError(f"transport URL {url!r}: {exc}") from None
    if not host or port is None or not (0 < port < 65536):
        raise ConfigError(f"transport URL {url!r}: expected {parts.scheme}://HOST:PORT")
    return parts.scheme, host, port


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(urls: list[str | None], keyed: bool, insecure: bool, what: str) -> None:
    """Refuse to bind or connect beyond loopback without a signing key unless ``insecure``."""
    if keyed or insecure:
        return
    for url in urls:
        if not url:
            continue
        host = url.split("/", 1)[1].rsplit(":", 1)[0] if url.startswith("tcp/") else \
            parse_url(url)[1]
        if not is_loopback(host):
            raise ConfigError(
                f"{what}: refusing to use {url} without --signing-key: beyond loopback anyone "
                "on that network could send unsigned commands or states. Give a key, or pass "
                "--insecure to accept that risk.")
