"""UDP transport: the vehicle side binds HOST:PORT and answers the last peer that wrote to it
(like pymavlink's ``udpin:``); the controller side sends to HOST:PORT from an ephemeral port and
accepts datagrams only from there (like ``udpout:``)."""

from __future__ import annotations

import select
import socket

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.link.transport.base import Transport

MAX_DATAGRAM = 65535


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
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)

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
        # select() takes the timeout to the microsecond (a socket timeout rounds to whole ms,
        # which would make a paced loop late by up to 1 ms per wait)
        if self.sock.fileno() < 0:
            raise ServiceError(f"{self.url}: receive on a closed socket")
        self.sock.setblocking(False)
        while True:
            try:
                ready, _, _ = select.select([self.sock], [], [],
                                            None if timeout is None else max(timeout, 0.0))
            except (OSError, ValueError) as exc:
                raise ServiceError(f"{self.url}: cannot wait on the socket: {exc}") from None
            if not ready:
                return None
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (TimeoutError, BlockingIOError, InterruptedError):
                return None
            except ConnectionRefusedError:  # ICMP from a not-yet-listening peer: ignore
                continue
            except OSError as exc:
                raise ServiceError(f"{self.url}: receive failed: {exc}") from None
            if self.listen:
                self.peer = addr
            return data

    def close(self) -> None:
        self.sock.close()


class UdpSender(Transport):
    """Send-only UDP to a fixed address (ground-station stream); receives what it answers."""

    def __init__(self, url: str) -> None:
        from auv_hil.link.transport.base import parse_url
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
