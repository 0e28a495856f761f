"""What the services keep of a run: the tlog of every frame, the ``--record`` of the trajectory
as a stream that survives a crash, and rate-limited log lines for what the link refuses (a flood
must not become a flood of log lines).

A record is written as it happens (:class:`RecordStream`): a header, then one row of float64 per
control instant, handed to the operating system at least every ``flush_s`` (1 s). A process
killed with SIGKILL leaves a file :func:`load_record` reads, holding every row but those of its
last second at most (the OS keeps what it was handed; a power cut is another matter: no fsync).
On a clean exit the service turns the stream into the usual ``.npz`` (same keys as before, so
``numpy.load`` reads it), atomically. :func:`load_record` reads both, so a reader need not know
whether the run finished.

The stream's layout (version 1), all little-endian:

- ``AUVHIL-REC 1\n``, the magic line;
- one line of JSON: ``{"columns": [[name, width], ...], "meta": {...}}``;
- rows of ``sum(width)`` float64, columns in that order. A row cut short by the kill is dropped.
"""

from __future__ import annotations

import json
import logging
import os
import struct
import time
import zipfile
from pathlib import Path

import numpy as np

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


REC_MAGIC = b"AUVHIL-REC 1\n"


class RecordStream:
    """A ``--record`` written row by row (see the module docstring for the layout).

    ``columns`` maps each name to its width (floats per row), in row order; ``meta`` is kept in
    the header (JSON: numbers and strings). Rows are buffered and handed to the OS when
    ``flush_s`` s (wall clock) have passed since the last time, and at :meth:`close`.
    """

    def __init__(self, path: str, columns: dict[str, int], meta: dict | None = None,
                 flush_s: float = 1.0) -> None:
        self.path, self.columns, self.flush_s = path, dict(columns), flush_s
        self.width = sum(self.columns.values())
        self.rows = 0
        header = json.dumps({"columns": [[k, w] for k, w in self.columns.items()],
                             "meta": meta or {}})
        try:
            self.fh = open(path, "wb")
        except OSError as exc:
            raise ConfigError(f"cannot write record {path}: {exc}") from None
        self.fh.write(REC_MAGIC + header.encode() + b"\n")
        self.fh.flush()
        self._flushed = time.monotonic()

    def append(self, *parts: np.ndarray | float) -> None:
        """One row: the columns' values in order (scalars or arrays of each column's width)."""
        row = np.concatenate([np.ravel(np.asarray(v, "<f8")) for v in parts])
        if row.size != self.width:
            raise ValueError(f"record row of {row.size} floats, the columns take {self.width}")
        self.fh.write(row.tobytes())
        self.rows += 1
        if time.monotonic() - self._flushed >= self.flush_s:
            self.fh.flush()
            self._flushed = time.monotonic()

    def close(self) -> dict[str, np.ndarray]:
        """Flush and close the stream; its columns as read back from the file."""
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        return load_record(self.path)


def load_record(path: str | Path) -> dict[str, np.ndarray]:
    """A ``--record`` file as a dict of arrays: a finished run's ``.npz`` or a stream that was
    cut short (each column an array of one row per recorded instant, ``frames`` the count of
    rows; the header's ``meta`` under ``meta`` as a dict). The stream is memory-mapped, not
    read into memory."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(len(REC_MAGIC))
        if head != REC_MAGIC:
            if zipfile.is_zipfile(path):
                with np.load(path) as z:
                    return {k: z[k] for k in z.files}
            raise ConfigError(f"{path}: neither a record stream nor an npz file")
        header = json.loads(fh.readline())
        offset = fh.tell()
    columns = [(str(k), int(w)) for k, w in header["columns"]]
    width = sum(w for _, w in columns)
    rows = (os.path.getsize(path) - offset) // (8 * width)
    data = (np.memmap(path, "<f8", "r", offset, (rows, width)) if rows
            else np.zeros((0, width)))
    out: dict = {}
    i = 0
    for name, w in columns:
        out[name] = data[:, i] if w == 1 else data[:, i:i + w]
        i += w
    out["frames"] = np.asarray(rows)
    out["meta"] = header.get("meta", {})
    return out


def save_npz_atomic(path: str, **arrays: np.ndarray) -> None:
    """Write an ``.npz`` next to ``path`` and rename it over ``path``: a reader sees the whole
    stream or the whole npz, never half of either."""
    tmp = f"{path}.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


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
