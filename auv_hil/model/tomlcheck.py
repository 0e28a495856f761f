"""Small validators for TOML data files: every error names the file and the dotted key."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from auv_hil.errors import ConfigError


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into :class:`ConfigError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None


class Section:
    """A view of one TOML table that checks keys and types as they are read.

    Call :meth:`done` at the end: any key that was never read is reported as unknown.
    """

    def __init__(self, data: Any, where: str, key: str = "") -> None:
        self.where = where
        self.key = key
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: '{key or '<top>'}' must be a table")
        self.data = dict(data)
        self._seen: set[str] = set()

    def _name(self, k: str) -> str:
        return f"{self.key}.{k}" if self.key else k

    def err(self, k: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.where}: key '{self._name(k)}': {msg}")

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k: str, default: Any = ..., ) -> Any:
        if k not in self.data:
            if default is ...:
                raise ConfigError(f"{self.where}: missing key '{self._name(k)}'")
            return default
        self._seen.add(k)
        return self.data[k]

    def section(self, k: str, default: Any = ...) -> Section:
        v = self.raw(k, {} if default is not ... else default)
        return Section(v, self.where, self._name(k))

    def number(self, k: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
        v = self.raw(k, default)
        return check_number(v, self.err, k, lo=lo, hi=hi, lo_open=lo_open)

    def integer(self, k: str, default: Any = ..., *, lo: int | None = None,
                hi: int | None = None) -> int:
        v = self.raw(k, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"must be an integer, got {type(v).__name__} {v!r}")
        if lo is not None and v < lo:
            raise self.err(k, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.err(k, f"must be <= {hi}, got {v}")
        return v

    def string(self, k: str, default: Any = ..., choices: Iterable[str] | None = None) -> str:
        v = self.raw(k, default)
        if not isinstance(v, str):
            raise self.err(k, f"must be a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in (c := tuple(choices)):
            raise self.err(k, f"must be one of {', '.join(c)}; got {v!r}")
        return v

    def boolean(self, k: str, default: Any = ...) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise self.err(k, f"must be true or false, got {v!r}")
        return v

    def vector(self, k: str, n: int, default: Any = ..., *, lo: float | None = None) -> list[float]:
        v = self.raw(k, default)
        return check_vector(v, n, self.err, k, lo=lo)

    def done(self) -> None:
        extra = sorted(set(self.data) - self._seen)
        if extra:
            raise ConfigError(f"{self.where}: unknown key '{self._name(extra[0])}'"
                              + (f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""))


def check_number(v: Any, err, k: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False) -> float:
    """Check that ``v`` is a finite real number within [lo, hi] (or (lo, hi] if ``lo_open``)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise err(k, f"must be a number, got {type(v).__name__} {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise err(k, f"must be finite, got {v!r}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise err(k, f"must be {'>' if lo_open else '>='} {lo}, got {x}")
    if hi is not None and x > hi:
        raise err(k, f"must be <= {hi}, got {x}")
    return x


def check_vector(v: Any, n: int, err, k: str, *, lo: float | None = None) -> list[float]:
    """Check that ``v`` is a list of ``n`` finite numbers."""
    if not isinstance(v, list) or len(v) != n:
        raise err(k, f"must be a list of {n} numbers, got {v!r}")
    return [check_number(x, err, f"{k}[{i}]", lo=lo) for i, x in enumerate(v)]


def builtin_names(kind: str) -> list[str]:
    """Names of the TOML files of ``kind`` ("vehicles", "scenarios") shipped with the package."""
    d = resources.files("auv_hil.model") / "data" / kind
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def data_file(kind: str, name_or_path: str | Path) -> Path:
    """The file of a built-in ``kind`` by name, or ``name_or_path`` as a path. A name that is
    neither a built-in nor an existing file is a ConfigError here; a missing ``*.toml`` path is
    reported by :func:`load_toml` ("file not found")."""
    s = str(name_or_path)
    if s in builtin_names(kind):
        return Path(str(resources.files("auv_hil.model") / "data" / kind / f"{s}.toml"))
    path = Path(s)
    if path.suffix != ".toml" and not path.exists():
        raise ConfigError(f"unknown {kind[:-1]} {s!r}: not a built-in "
                          f"({', '.join(builtin_names(kind))}) and no such file")
    return path
