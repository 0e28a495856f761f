"""Transports behind one interface, chosen by URL (``udp://HOST:PORT``, ``zenoh://HOST:PORT``).

A transport moves opaque datagrams (raw MAVLink 2 frames); it never sees a matrix. Waiting is
event-driven: ``recv(timeout)`` blocks on the socket or the subscriber queue, never spins.
"""

from .base import Transport, open_transport, parse_url

__all__ = ["Transport", "open_transport", "parse_url"]
