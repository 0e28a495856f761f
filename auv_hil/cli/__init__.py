"""The ``auv-hil`` command line: one entry point, one subcommand per job.

Every subcommand has ``--help``; bad arguments and bad files print one line naming what is wrong
and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from auv_hil.cli import commands as cmd
from auv_hil.cli import services as svc
from auv_hil.errors import ConfigError, NumericalError, ServiceError
from auv_hil.service.svcconfig import expand_config


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``auv-hil`` parser with every subcommand registered (``subcommands``: by name)."""
    p = _Parser(prog="auv-hil", description="MAVLink HIL bridge and simulator for AUV dynamic "
                "positioning with the velocity-form LPV-MPC (Jimoh, Yue & Kucukdemiral 2023).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser,
                           metavar="COMMAND")
    for register in (*cmd.REGISTRY, *svc.REGISTRY):
        register(sub)
    p.subcommands = sub.choices  # type: ignore[attr-defined]  # for svcconfig
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``auv-hil`` console script."""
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
    except (ConfigError, ServiceError, NumericalError) as exc:
        print(f"auv-hil {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
