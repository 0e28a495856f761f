"""UDP transport: the vehicle side binds HOST:PORT and answers the last peer that sent it a valid
frame (like pymavlink's ``udpin:``, but garbage from elsewhere cannot take the link over); the
controller side sends to HOST:PORT from an ephemeral port and accepts datagrams only from there
(like ``udpout:``)."""

from __future__ import annotations

import select
import socket
import struct
import sys
import time

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.link.transport.base import Transport, parse_url

MAX_DATAGRAM = 65535
# The kernel's receive time of each datagram: SO_TIMESTAMPNS (Linux asm-generic/socket.h: 35;
# Python's socket module does not name it), delivered with the datagram as an SCM_TIMESTAMPNS
# control message (the same number) holding a struct timespec of CLOCK_REALTIME.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_TIMESPEC = struct.Struct("@ll")
RCVBUF_BYTES = 4 << 20   # bursts: ~30 000 small frames, over a second of a 20 000/s flood


def set_rcvbuf(sock: socket.socket, size: int) -> int:
    """Ask for a receive buffer of ``size`` bytes (beyond net.core.rmem_max where we are
    allowed to, SO_RCVBUFFORCE); returns what the kernel granted."""
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    try:
        if force is None:
            raise PermissionError
        sock.setsockopt(socket.SOL_SOCKET, force, size)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


class UdpTransport(Transport):
    def __init__(self, host: str, port: int, listen: bool) -> None:
        self.url = f"udp://{host}:{port}"
        self.listen = listen
        self.peer: tuple[str, int] | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if listen:
                self.sock.bind((host, port))
            else:
                self.sock.bind(("127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0",
                                0))
                self.sock.connect((host, port))
                self.peer = (host, port)
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"{self.url}: cannot {'bind' if listen else 'connect'}: "
                              f"{exc}") from None
        self.rcvbuf = set_rcvbuf(self.sock, RCVBUF_BYTES)
        self.arrivals: list[float] = []
        self._stamped = False
        self._rx = 0.0

    def stamp_arrivals(self) -> bool:
        """Ask the kernel to stamp each datagram's arrival (SO_TIMESTAMPNS); False where it
        cannot (``arrivals`` then stays empty and messages carry no ``arrived``: a reader times
        them itself, the operator at its poll). Linux turns the stamping on for the
        machine a moment after the first socket asks (a deferred static key): a datagram that
        comes in that moment is stamped when it is read."""
        if SO_TIMESTAMPNS is None:
            return False
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        except OSError:
            return False
        self._stamped = True
        return True

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def has_peer(self) -> bool:
        return self.peer is not None

    def send(self, data: bytes) -> bool:
        try:
            if self.listen:
                if self.peer is None:
                    return False
                self.sock.sendto(data, self.peer)
            else:
                self.sock.send(data)
            return True
        except OSError:  # peer gone (ICMP refused), buffer full: the link drops it
            return False

    def recv(self, timeout: float | None) -> bytes | None:
        """The next datagram, or None after ``timeout`` s. A closed or failed socket is a
        :class:`~auv_hil.errors.ServiceError`, not a timeout."""
        got = self.recv_many(timeout, 1)
        return got[0][0] if got else None

    def _wait(self, timeout: float | None) -> bool:
        # select() takes the timeout to the microsecond (a socket timeout rounds to whole ms,
        # which would make a paced loop late by up to 1 ms per wait)
        try:
            ready, _, _ = select.select([self.sock], [], [],
                                        None if timeout is None else max(timeout, 0.0))
        except (OSError, ValueError) as exc:
            raise ServiceError(f"{self.url}: cannot wait on the socket: {exc}") from None
        return bool(ready)

    def _read(self) -> tuple[bytes, tuple[str, int]] | None:
        """One datagram if one is waiting (the socket is non-blocking), else None; its arrival
        time in ``_rx`` when stamped."""
        while True:
            try:
                if not self._stamped:
                    return self.sock.recvfrom(MAX_DATAGRAM)
                data, anc, _flags, addr = self.sock.recvmsg(MAX_DATAGRAM,
                                                            socket.CMSG_SPACE(_TIMESPEC.size))
                self._rx = time.time()
                for level, kind, raw in anc:
                    if (level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS
                            and len(raw) >= _TIMESPEC.size):
                        sec, nsec = _TIMESPEC.unpack_from(raw)
                        self._rx = sec + nsec * 1e-9
                return data, addr
            except (BlockingIOError, InterruptedError, TimeoutError):
                return None
            except ConnectionRefusedError:  # ICMP from a not-yet-listening peer: ignore
                continue
            except OSError as exc:
                raise ServiceError(f"{self.url}: receive failed: {exc}") from None

    def recv_many(self, timeout: float | None, limit: int,
                  spin: float = 0.0) -> list[tuple[bytes, object]]:
        """Up to ``limit`` datagrams with their source address, in one drain of the socket:
        the first waits up to ``timeout`` s (polling without sleep for the first ``spin`` s),
        the rest are taken only if already queued. The vehicle side answers a source only once
        :meth:`confirm_peer` is called for it (a valid frame came from there), so garbage from
        another address cannot turn the link away from the controller."""
        if self.sock.fileno() < 0:
            raise ServiceError(f"{self.url}: receive on a closed socket")
        self.sock.setblocking(False)
        self.arrivals = []
        got = self._read()
        if got is None and spin > 0:
            end = time.monotonic() + (spin if timeout is None else min(spin, timeout))
            while got is None and time.monotonic() < end:
                got = self._read()
        if got is None:
            wait = timeout if timeout is None or not spin else max(0.0, timeout - spin)
            if not self._wait(wait):
                return []
            got = self._read()
        out: list[tuple[bytes, object]] = []
        arrivals: list[float] = []
        while got is not None:
            out.append(got)
            if self._stamped:
                arrivals.append(self._rx)
            if len(out) >= limit:
                break
            got = self._read()
        self.arrivals = arrivals
        return out

    def confirm_peer(self, source: object) -> None:
        if self.listen and source is not None:
            self.peer = source  # type: ignore[assignment]

    def is_peer(self, source: object) -> bool:
        return not self.listen or source == self.peer

    def close(self) -> None:
        self.sock.close()


class UdpSender(Transport):
    """Send-only UDP to a fixed address (ground-station stream); receives what it answers."""

    def __init__(self, url: str) -> None:
        scheme, host, port = parse_url(url)
        if scheme != "udp":
            raise ConfigError(f"{url}: the ground-station link is udp://HOST:PORT")
        self._t = UdpTransport(host, port, listen=False)
        self.url = self._t.url

    def send(self, data: bytes) -> bool:
        return self._t.send(data)

    def recv(self, timeout: float | None) -> bytes | None:
        return self._t.recv(timeout)

    def close(self) -> None:
        self._t.close()
