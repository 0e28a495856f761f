"""Transports behind one interface, chosen by URL (``udp://HOST:PORT``, ``zenoh://HOST:PORT``).

A transport moves opaque datagrams (raw MAVLink 2 frames); it never sees a matrix. Waiting is
event-driven: ``recv(timeout)`` blocks on the socket or the subscriber queue, never spins.
"""

from auv_hil.link.transport.base import SIDES, Transport, parse_url
from auv_hil.link.transport.udp import UdpTransport
from auv_hil.link.transport.zenoh_link import ZenohTransport


def open_transport(url: str, side: str, sysid: int = 1,
                   zenoh_connect: str | None = None, polled: bool = False) -> Transport:
    """Open the transport named by ``url`` for the vehicle or the controller side."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}")
    scheme, host, port = parse_url(url)
    if scheme == "udp":
        return UdpTransport(host, port, listen=(side == "vehicle"))
    return ZenohTransport(host, port, side, sysid, zenoh_connect, polled)

__all__ = ["Transport", "open_transport", "parse_url"]
