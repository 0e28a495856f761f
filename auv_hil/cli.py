"""The ``auv-hil`` command line: one entry point, one subcommand per job.

Every subcommand has ``--help``; bad arguments and bad files print one line naming what is wrong
and exit with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from .errors import ConfigError, ModelError

# Pin BLAS threads before numpy is imported anywhere (default threading multiplies p99 by 20).
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def floats(n: int, what: str):
    """argparse type: a comma-separated list of n finite numbers."""
    def parse(text: str) -> list[float]:
        import math
        try:
            vals = [float(x) for x in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, "
                                             f"got {text!r}") from None
        if len(vals) != n or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{what} must be {n} finite comma-separated numbers, "
                                             f"got {text!r}")
        return vals
    parse.vector_len = n  # type: ignore[attr-defined]  # read by svcconfig
    return parse


def number(lo: float, hi: float = float("inf"), lo_open: bool = False):
    """argparse type: a finite number in [lo, hi] ((lo, hi] with ``lo_open``)."""
    import math

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
            rng = f"{'>' if lo_open else '>='} {lo:g}" + ("" if hi == float("inf")
                                                            else f" and <= {hi:g}")
            raise argparse.ArgumentTypeError(f"expected a finite number {rng}, got {text!r}")
        return v
    parse.numeric = True  # type: ignore[attr-defined]  # read by svcconfig
    return parse


positive = number(0.0, lo_open=True)


def build_parser() -> argparse.ArgumentParser:
    from . import cli_commands as cmd

    p = _Parser(prog="auv-hil", description="MAVLink HIL bridge and simulator for AUV dynamic "
                "positioning with the velocity-form LPV-MPC (Jimoh, Yue & Kucukdemiral 2023).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser,
                           metavar="COMMAND")
    from . import cli_services as svc
    for register in (*cmd.REGISTRY, *svc.REGISTRY):
        register(sub)
    p.subcommands = sub.choices  # type: ignore[attr-defined]  # for svcconfig
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``auv-hil`` console script."""
    from .svcconfig import expand_config
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv = expand_config(parser.subcommands, argv)
    except ConfigError as exc:
        print(f"auv-hil {argv[0]}: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, ModelError) as exc:
        print(f"auv-hil {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
