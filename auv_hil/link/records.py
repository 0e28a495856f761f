"""What the link layer keeps of its traffic: the tlog of every frame, and rate-limited log lines
for what it refuses (a flood must not become a flood of log lines)."""

from __future__ import annotations

import logging
import struct
import time

from auv_hil.errors import ConfigError

log = logging.getLogger("auv_hil")


class Tlog:
    """Standard tlog: each frame preceded by its 8-byte big-endian receive/send time in us since
    the Unix epoch; readable by ``mavutil.mavlink_connection(path)`` and ``mavlogdump.py``."""

    def __init__(self, path: str | None) -> None:
        self.fh = None
        if path:
            try:
                self.fh = open(path, "wb")
            except OSError as exc:
                raise ConfigError(f"cannot write tlog {path}: {exc}") from None

    def write(self, frame: bytes) -> None:
        if self.fh is not None and frame:
            self.fh.write(struct.pack(">Q", int(time.time() * 1e6)) + frame)

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None


class RateLimitedLog:
    """At most one log line per kind every ``period`` seconds (with a suppressed-count)."""

    def __init__(self, period: float = 5.0) -> None:
        self.period = period
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, kind: str, msg: str) -> None:
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self.period:
            n = self._suppressed.pop(kind, 0)
            log.warning("%s%s", msg, f" (+{n} similar suppressed)" if n else "")
            self._last[kind] = now
        else:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
