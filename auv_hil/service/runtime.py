"""Pieces both services share: stop-on-signal, stats output, the output-path check (the tlog
recorder and the rate-limited log are the link's: ``auv_hil.link.records``)."""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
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


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def check_output_dirs(*paths: str | None) -> None:
    """ConfigError if an output file's directory does not exist or this process cannot write
    there (under the systemd units only the StateDirectory is writable)."""
    for p in paths:
        if not p:
            continue
        parent = Path(p).parent
        if not parent.is_dir():
            raise ConfigError(f"{p}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise ConfigError(f"{p}: directory {parent} is not writable by this process")
