"""Service configuration files: every flag of ``auv-hil plant`` / ``bridge`` from a TOML file.

A key is a flag's long name without the dashes, in snake_case (``--latency-ms`` is
``latency_ms``). The file is read before the command line and turned into flags placed ahead of
the user's, so argparse's own types, choices and required checks apply to both and **a flag on
the command line wins** over the file (for repeatable flags such as ``--outage`` the command
line replaces the file's list). Errors name the file and the key.

TOML types: strings for paths and URLs, numbers for numeric flags, ``true``/``false`` for
switches, arrays of numbers for vector flags (``max_wrench = [800, 800, 800, 300, 300, 300]``;
a plain number where one value will do, ``operator_envelope = 200``), and arrays of such arrays
for repeatable vector flags (``outage = [[5.0, 1.0]]``).

The flags themselves, and so the keys, come from the services' config classes, one declaration
per option (``auv_hil.service.options``).
"""

from __future__ import annotations

import argparse
import tomllib
from collections.abc import Sequence
from pathlib import Path

from auv_hil.errors import ConfigError

_NOT_IN_FILE = {"help", "config", "check_config"}


def _long_flag(action: argparse.Action) -> str:
    return max(action.option_strings, key=len)


def _on_command_line(action: argparse.Action, argv: Sequence[str]) -> bool:
    return any(a == o or a.startswith(o + "=") for a in argv for o in action.option_strings)


def _scalar(where: str, action: argparse.Action, v) -> str:
    """One TOML value as the argv token argparse will type-check."""
    vector = getattr(action.type, "vector_len", None)
    numeric = action.type is int or getattr(action.type, "numeric", False)
    if vector is not None:
        if 1 in getattr(action.type, "counts", ()) and isinstance(v, int | float) \
                and not isinstance(v, bool):
            v = [v]            # a vector that may be one number: the number itself will do
        if not isinstance(v, list) or not all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            raise ConfigError(f"{where}: expected an array of {vector} numbers, got {v!r}")
        return ",".join(repr(float(x)) for x in v)
    if numeric:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{where}: expected a number, got {v!r}")
        if action.type is int and not isinstance(v, int):
            raise ConfigError(f"{where}: expected an integer, got {v!r}")
        return repr(v)
    if not isinstance(v, str):
        raise ConfigError(f"{where}: expected a string, got {v!r}")
    return v


def _check_token(where: str, action: argparse.Action, token: str) -> None:
    if action.type is not None:
        try:
            value = action.type(token)
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None
    else:
        value = token
    if action.choices is not None and value not in action.choices:
        raise ConfigError(f"{where}: {value!r} is not one of {sorted(action.choices)}")


def file_args(parser: argparse.ArgumentParser, path: str, argv: Sequence[str]) -> list[str]:
    """The flags a TOML file stands for, minus those ``argv`` gives itself (they win)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path}: not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from None
    actions = {a.dest: a for a in parser._actions if a.option_strings}
    out: list[str] = []
    for key, v in data.items():
        where = f"config file {path}: key '{key}'"
        action = actions.get(key)
        if action is None or key in _NOT_IN_FILE:
            known = ", ".join(sorted(k for k in actions if k not in _NOT_IN_FILE))
            raise ConfigError(f"{where}: unknown key (known: {known})")
        if _on_command_line(action, argv):
            continue
        flag = _long_flag(action)
        if isinstance(action, argparse._StoreTrueAction):
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: expected true or false, got {v!r}")
            out += [flag] if v else []
        elif isinstance(action, argparse._AppendAction):
            if not isinstance(v, list):
                raise ConfigError(f"{where}: expected an array (the flag is repeatable), "
                                  f"got {v!r}")
            for i, item in enumerate(v):
                at = f"config file {path}: key '{key}[{i}]'"
                token = _scalar(at, action, item)
                _check_token(at, action, token)
                out += [flag, token]
        else:
            token = _scalar(where, action, v)
            _check_token(where, action, token)
            out += [flag, token]
    return out


def expand_config(subparsers: dict[str, argparse.ArgumentParser],
                  argv: Sequence[str]) -> list[str]:
    """``argv`` with the flags of ``--config FILE`` inserted right after the subcommand."""
    argv = list(argv)
    if not argv or argv[0] not in subparsers:
        return argv
    sub = subparsers[argv[0]]
    if not any(a.dest == "config" for a in sub._actions):
        return argv
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config")
    known, _ = pre.parse_known_args(argv[1:])
    if known.config is None:
        return argv
    return [argv[0], *file_args(sub, known.config, argv[1:]), *argv[1:]]


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and ``--check-config`` for a service subcommand."""
    g = p.add_argument_group("configuration file")
    g.add_argument("--config", metavar="TOML",
                   help="read flags from this file (keys are flag names in snake_case); "
                   "a flag on the command line wins")
    g.add_argument("--check-config", action="store_true",
                   help="validate the configuration (flags, file, scenario, vehicle, key, "
                   "addresses) and exit without opening the link")
