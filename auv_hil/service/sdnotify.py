"""systemd service notification (``Type=notify``, ``WatchdogSec=``), from the control loop.

The protocol is the one documented in sd_notify(3): newline-separated ``KEY=VALUE`` assignments
in one datagram to the AF_UNIX socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the
abstract namespace). It is a dozen lines, so we speak it directly rather than depend on
``systemd-python`` (needs libsystemd headers to build) or the ``sdnotify`` package (unmaintained
since 2017). Without ``$NOTIFY_SOCKET`` (not started by systemd) every call is a no-op.

The services call :meth:`Notifier.tick` from their loops, never from a thread, so a loop that
hangs stops the ``WATCHDOG=1`` pings and systemd restarts the service after ``WatchdogSec``.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable

log = logging.getLogger("auv_hil")


class Notifier:
    """READY / STATUS / WATCHDOG / STOPPING to systemd (or nothing, outside systemd)."""

    def __init__(self, env: dict[str, str] | None = None, status_period: float = 1.0) -> None:
        env = dict(os.environ) if env is None else env
        self.addr: str | bytes | None = None
        path = env.get("NOTIFY_SOCKET", "")
        if path.startswith("@"):
            self.addr = b"\0" + path[1:].encode()
        elif path.startswith("/"):
            self.addr = path
        elif path:
            log.warning("NOTIFY_SOCKET=%r is neither a path nor @abstract: not notifying", path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) if self.addr else None
        if self.sock is not None:   # a receiver that does not read must never stall the loop
            self.sock.setblocking(False)
        # systemd sets WATCHDOG_PID when the watchdog is meant for one process only
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        mine = not pid or pid == str(os.getpid())
        self.watchdog_period = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 and mine \
            else None  # ping at half the timeout, as sd_watchdog_enabled(3) advises
        self.status_period = status_period
        self.sent = 0
        self.errors = 0
        self._last_wd = -1e9
        self._last_status = -1e9

    @property
    def active(self) -> bool:
        return self.sock is not None

    def notify(self, *assignments: str) -> bool:
        """Send one datagram of ``KEY=VALUE`` lines without waiting; False (counted) if it
        could not go (a full receive queue drops it: the next tick sends a fresh one)."""
        if self.sock is None or not assignments:
            return False
        try:
            self.sock.sendto("\n".join(assignments).encode(), self.addr)
        except OSError as exc:
            self.errors += 1
            if self.errors == 1:
                log.warning("sd_notify to %r failed: %s", self.addr, exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> None:
        self.notify("READY=1", f"MAINPID={os.getpid()}", *([f"STATUS={status}"] if status else []))

    def tick(self, status: Callable[[], str] | None = None) -> None:
        """Call from the control loop: WATCHDOG=1 every half timeout, STATUS= every period."""
        if self.sock is None:
            return
        now = time.monotonic()
        lines = []
        if self.watchdog_period is not None and now - self._last_wd >= self.watchdog_period:
            lines.append("WATCHDOG=1")
            self._last_wd = now
        if status is not None and now - self._last_status >= self.status_period:
            lines.append(f"STATUS={status()}")
            self._last_status = now
        self.notify(*lines)

    def stopping(self, status: str = "") -> None:
        self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
