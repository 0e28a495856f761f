"""Progress with an ETA on stderr for long work: campaign, fuzz, soak, bench, warm-cache and the
firmware SITL (``sitl --ardusub-sitl``).

The bar is tqdm's. Why tqdm (and not rich): it is well kept (maintained since 2015, regular
releases), small, pure Python with no dependency of its own, and does exactly this: a count, a
rate and an ETA, redrawn on one line of stderr at most 5 times a second. rich would bring a
whole rendering engine (and its own dependencies) for one bar.

A bar is shown only when asked for (``enabled``) -- the commands ask with :func:`wanted`: stderr
is a terminal and ``--quiet`` was not given. In a pipe, a log file, under systemd or in CI
nothing is drawn, and stdout (tables, JSON) is never touched. Library callers get no bar unless
they pass ``progress=True``.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:   # tqdm is imported when a bar is made: the services' start-up never pays
    from tqdm import tqdm


def wanted(quiet: bool = False, stream: TextIO | None = None) -> bool:
    """Whether to draw progress: not ``quiet`` and ``stream`` (default stderr) a terminal."""
    stream = sys.stderr if stream is None else stream
    return not quiet and bool(getattr(stream, "isatty", lambda: False)())


def add_quiet_flag(parser: argparse.ArgumentParser) -> None:
    """``-q/--quiet``: no progress on stderr (stdout is the same either way)."""
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bar on stderr (shown only on a terminal anyway)")


def wanted_by(args: argparse.Namespace) -> bool:
    """:func:`wanted` for a command's parsed arguments (``--quiet``, if it has one)."""
    return wanted(getattr(args, "quiet", False))


def bar(total: float | None, desc: str, unit: str = "it", enabled: bool = False) -> tqdm:
    """A progress bar of ``total`` ``unit`` on stderr, or a silent one (``enabled`` False):
    both take ``update(n)``, ``set_postfix_str`` and ``close`` and work as context managers.
    ``total`` may be fractional (seconds of a run) or None (a count without an ETA)."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled,
                dynamic_ncols=True, leave=False, mininterval=0.2,
                bar_format=None if unit != "s" else
                "{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
