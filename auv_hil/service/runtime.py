"""Pieces both services share: stop-on-signal, tlog recorder, stats output, rate-limited logs,
the output-path check."""

from __future__ import annotations

import json
import logging
import signal
import struct
import threading
import time
from pathlib import Path

from auv_hil.errors import ConfigError

log = logging.getLogger("auv_hil")


class StopFlag:
    """Set by SIGINT/SIGTERM; loops check it between bounded waits."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def install(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())
        return self

    def __bool__(self) -> bool:
        return self.event.is_set()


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


def write_json(path: str, data: dict) -> None:
    """Write a JSON report, naming the file on failure."""
    try:
        Path(path).write_text(json.dumps(data, indent=2) + "\n")
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc}") from None


def write_stats(path: str | None, stats: dict) -> None:
    """Write the stats JSON atomically (tmp file + rename)."""
    if not path:
        return
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(stats, indent=2) + "\n")
    tmp.replace(p)


def percentiles_ms(values_s: list[float]) -> dict[str, float | None]:
    """median and p99 in ms of a list of seconds (None when empty)."""
    if not values_s:
        return {"median": None, "p99": None}
    import numpy as np
    a = np.asarray(values_s) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def check_output_dirs(*paths: str | None) -> None:
    """ConfigError if an output file's directory does not exist or this process cannot write
    there (under the systemd units only the StateDirectory is writable)."""
    import os
    for p in paths:
        if not p:
            continue
        parent = Path(p).parent
        if not parent.is_dir():
            raise ConfigError(f"{p}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise ConfigError(f"{p}: directory {parent} is not writable by this process")
