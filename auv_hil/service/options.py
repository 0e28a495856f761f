"""Service options declared once: a config dataclass field with an :func:`option` is the flag.

One declaration -- the field's type and default, and the option's help, unit, value type,
choices and rule -- gives three things:

* the argparse option (:func:`add_options`): ``--field-name`` unless ``flag`` says otherwise,
  typed and checked by the value type, in ``group`` if one is named;
* the ``--config`` TOML key: the flag's long name in snake_case (``auv_hil.service.svcconfig``
  reads it off the argparse option, so a file is checked exactly as the command line is);
* the ``--check-config`` rule (:func:`check_options`, called by the config's ``validate``): the
  value type's range, the choices and the option's own ``rule``, on the typed value, so a config
  built in code is held to what the command line is.

:func:`from_args` builds the config from parsed arguments: a flag not given leaves the field's
default. A group of fields that is a dataclass of its own (the link impairment) is declared with
:func:`nested` and a :class:`Nested` table of options for its fields.

Value types are small callables (argparse's ``type``) that also check a typed value:
:class:`Number`, :class:`Vector`, :class:`Parsed` (a small object from a vector), ``int`` and
``str``; a custom one needs ``__call__(text)`` and ``check(name, value, unit)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from auv_hil.errors import ConfigError

_KEY = "auv_hil.option"


class Number:
    """A finite number in [lo, hi] ((lo, hi] with ``lo_open``): argparse type and check."""

    numeric = True   # read by svcconfig: a TOML number

    def __init__(self, lo: float, hi: float = math.inf, lo_open: bool = False) -> None:
        self.lo, self.hi, self.lo_open = lo, hi, lo_open

    def _range(self) -> str:
        return (f"{'>' if self.lo_open else '>='} {self.lo:g}"
                + ("" if self.hi == math.inf else f" and <= {self.hi:g}"))

    def _ok(self, v: float) -> bool:
        return (math.isfinite(v) and (v > self.lo if self.lo_open else v >= self.lo)
                and v <= self.hi)

    def __call__(self, text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not self._ok(v):
            raise argparse.ArgumentTypeError(f"expected a finite number {self._range()}, got "
                                             f"{text!r}")
        return v

    def check(self, name: str, value: Any, unit: str = "") -> None:
        if isinstance(value, bool) or not isinstance(value, int | float) or not self._ok(value):
            raise ConfigError(f"{name} must be a finite number {self._range()}"
                              f"{' ' + unit if unit else ''}, got {value!r}")


class Vector:
    """``n`` comma-separated finite numbers (one of several counts if ``n`` is a tuple), as a
    list; ``what`` names the flag in the messages (set by :func:`add_options`)."""

    def __init__(self, n: int | tuple[int, ...], what: str = "") -> None:
        self.counts = (n,) if isinstance(n, int) else tuple(n)
        self.what = what

    @property
    def vector_len(self) -> str:
        """The counts, as words (read by svcconfig: a TOML array of numbers)."""
        c = [str(k) for k in self.counts]
        return c[0] if len(c) == 1 else f"{', '.join(c[:-1])} or {c[-1]}"

    def named(self, what: str) -> Vector:
        """This type, its messages naming the flag ``what``."""
        return Vector(self.counts, what)

    def __call__(self, text: str) -> list[float]:
        try:
            vals = [float(x) for x in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{self.what} must be {self.vector_len} "
                                             f"comma-separated numbers, got {text!r}") from None
        if len(vals) not in self.counts or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{self.what} must be {self.vector_len} finite "
                                             f"comma-separated numbers, got {text!r}")
        return vals

    def check(self, name: str, value: Any, unit: str = "") -> None:
        ok = (isinstance(value, Sequence) and len(value) in self.counts
              and all(isinstance(v, int | float) and math.isfinite(v) for v in value))
        if not ok:
            raise ConfigError(f"{name} needs {self.vector_len} finite values"
                              f"{' (' + unit + ')' if unit else ''}, got {value!r}")


class Parsed:
    """A value built from a :class:`Vector` by ``build`` (which raises ConfigError on values
    it does not take), checked as an instance of ``cls``: a small settings object as one flag
    (``--operator-envelope``)."""

    def __init__(self, vector: Vector, build: Callable[[list[float]], Any], cls: type) -> None:
        self.vector, self.build, self.cls = vector, build, cls

    @property
    def vector_len(self) -> str:
        """The counts, as words (svcconfig's message)."""
        return self.vector.vector_len

    @property
    def counts(self) -> tuple[int, ...]:
        """How many numbers the vector may have."""
        return self.vector.counts

    def named(self, what: str) -> Parsed:
        """This type, its messages naming the flag ``what``."""
        return Parsed(self.vector.named(what), self.build, self.cls)

    def __call__(self, text: str) -> Any:
        values = self.vector(text)
        try:
            return self.build(values)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    def check(self, name: str, value: Any, unit: str = "") -> None:
        if not isinstance(value, self.cls):
            raise ConfigError(f"{name} must be of type {self.cls.__name__}, got {value!r}")


def _check_int(name: str, value: Any, unit: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")


def _check_str(name: str, value: Any, unit: str = "") -> None:
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class Option:
    """How one config field is offered: the flag and its help, and what a value must be."""

    help: str | None = None
    type: Callable[[str], Any] = str     # argparse's type; also checks typed values (check())
    flag: str | None = None              # default: --field-name
    metavar: str | None = None
    choices: Sequence[str] | None = None
    unit: str = ""                       # of the value, in messages
    switch: bool = False                 # a flag without a value (store_true) ...
    negate: bool = False                 # ... that sets the field False (--no-wait)
    repeat: bool = False                 # repeatable (append): a tuple of values
    required: bool = False               # on the command line (a field without a default)
    group: str | None = None             # argparse group title
    rule: Callable[[Any], None] | None = None   # more checks on the typed value (ConfigError)

    def flag_for(self, name: str) -> str:
        """The long flag of field ``name``."""
        return self.flag or "--" + name.replace("_", "-")

    def check(self, name: str, value: Any) -> None:
        """ConfigError unless ``value`` is what this option takes (``--check-config``)."""
        values = value if self.repeat else (value,)
        for v in values:
            if self.switch:
                if not isinstance(v, bool):
                    raise ConfigError(f"{name} must be true or false, got {v!r}")
                continue
            check = getattr(self.type, "check", None) or {int: _check_int,
                                                            str: _check_str}.get(self.type)
            if check is not None:
                check(name, v, self.unit)
            if self.choices is not None and v not in self.choices:
                raise ConfigError(f"{name} must be one of {tuple(self.choices)}, got {v!r}")
        if self.rule is not None:
            self.rule(value)


@dataclass(frozen=True)
class Nested:
    """Options for the fields of a dataclass that is one field of a config (the impairment)."""

    cls: type
    title: str
    options: dict[str, Option]

    def add_to(self, p: argparse.ArgumentParser) -> None:
        """The fields' flags, in a group of their own."""
        g = p.add_argument_group(self.title)
        for name, opt in self.options.items():
            _add(g, name, opt)

    def from_args(self, args: argparse.Namespace):
        """The dataclass from parsed arguments (its defaults for the flags not given)."""
        kw = {name: v for name, opt in self.options.items()
              if (v := _value(args, name, opt)) is not None}
        return self.cls(**kw)

    def check(self, name: str, value: Any) -> None:
        """ConfigError naming ``name.field`` unless each field holds what its option takes."""
        for sub, opt in self.options.items():
            opt.check(f"{name}.{sub}", getattr(value, sub))


def option(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
           **how: Any) -> Any:
    """A config field that is a service option: ``default`` as for a dataclass field (none: the
    flag is required), the rest as :class:`Option`."""
    opt = Option(required=default is dataclasses.MISSING
                 and default_factory is dataclasses.MISSING, **how)
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={_KEY: opt})


def nested(spec: Nested) -> Any:
    """A config field that is a dataclass of options (``spec``); its default: the dataclass'."""
    return dataclasses.field(default_factory=spec.cls, metadata={_KEY: spec})


def declared(cls: type) -> list[tuple[str, Option | Nested]]:
    """(field name, option) of a config class: its own fields first, then its bases'."""
    own = set(cls.__dict__.get("__annotations__", {}))
    fs = [(f.name, f.metadata[_KEY]) for f in dataclasses.fields(cls) if _KEY in f.metadata]
    return [x for x in fs if x[0] in own] + [x for x in fs if x[0] not in own]


def _dest(name: str, opt: Option) -> str:
    """argparse's dest, and so the TOML key: the flag's long name in snake_case."""
    return opt.flag_for(name).lstrip("-").replace("-", "_")


def _add(p, name: str, opt: Option) -> None:
    """The argparse option of field ``name`` on ``p`` (a parser or a group)."""
    flag = opt.flag_for(name)
    kw: dict[str, Any] = {"dest": _dest(name, opt), "help": opt.help}
    if opt.switch:
        kw["action"] = "store_true"
    else:
        named = getattr(opt.type, "named", None)
        kw.update(type=named(flag) if named else opt.type, metavar=opt.metavar,
                  choices=opt.choices, required=opt.required)
        if opt.repeat:
            kw.update(action="append")
    p.add_argument(flag, **kw)


def add_options(p: argparse.ArgumentParser, cls: type) -> None:
    """The argparse options of every field of ``cls`` declared with :func:`option`."""
    groups: dict[str, Any] = {}
    for name, opt in declared(cls):
        if isinstance(opt, Nested):
            opt.add_to(p)
            continue
        if opt.group is not None and opt.group not in groups:
            groups[opt.group] = p.add_argument_group(opt.group)
        _add(p if opt.group is None else groups[opt.group], name, opt)


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def _value(args: argparse.Namespace, name: str, opt: Option) -> Any:
    """The field's value from ``args``, or None: not given (the field's default)."""
    v = getattr(args, _dest(name, opt))
    if opt.switch:
        return (not v if opt.negate else True) if v else None
    return _tuples(v)


def from_args(cls: type, args: argparse.Namespace):
    """``cls`` from parsed arguments: each declared field from its flag (its default when not
    given)."""
    kw: dict[str, Any] = {}
    for name, opt in declared(cls):
        v = opt.from_args(args) if isinstance(opt, Nested) else _value(args, name, opt)
        if v is not None:
            kw[name] = v
    return cls(**kw)


def check_options(cfg: Any) -> None:
    """ConfigError naming the field unless every declared field holds what its option takes
    (a None default stays allowed: not set)."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    for name, opt in declared(type(cfg)):
        v = getattr(cfg, name)
        if v is None and defaults.get(name) is None:
            continue
        opt.check(name, v)
