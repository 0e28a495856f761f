"""What the service subcommands share: the options both services declare (logging aside:
kernels, busy-poll, the ArduSub scale, the link impairment, signing, tlog and counters), the
process flags (``-v``, ``--cpu``, the configuration file), start-up and ``--check-config``.

A service's options are the fields of its config dataclass (``plant_sim.config.PlantConfig``,
``bridge.config.BridgeConfig``), each declared once with :func:`auv_hil.service.options.option`;
the fields both have are :class:`ServiceConfig`'s, here.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass

from auv_hil.errors import ConfigError
from auv_hil.link.endpoint import MAX_BUSY_POLL_US
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.wire import ardusub
from auv_hil.model.packing import KERNELS
from auv_hil.service.options import Nested, Number, Option, Vector, add_options, nested, option
from auv_hil.service.runtime import StopFlag, setup_logging
from auv_hil.service.svcconfig import add_config_args


def floats(n: int, what: str) -> Vector:
    """argparse type: a comma-separated list of n finite numbers."""
    return Vector(n, what)


def number(lo: float, hi: float = float("inf"), lo_open: bool = False) -> Number:
    """argparse type: a finite number in [lo, hi] ((lo, hi] with ``lo_open``)."""
    return Number(lo, hi, lo_open)


positive = number(0.0, lo_open=True)
nonneg = number(0.0)
fraction = number(0.0, 1.0)

IMPAIRMENT = Nested(Impairment, "link impairment (seeded; applied to what this side sends)", {
    "latency_ms": Option(type=nonneg, unit="ms", help="one-way delay (ms)"),
    "jitter_ms": Option(type=nonneg, unit="ms", help="delay std. deviation (ms)"),
    "loss": Option(type=fraction, help="drop probability, 0..1"),
    "reorder": Option(type=fraction,
                      help="probability a datagram is held back so later ones overtake it"),
    "seed": Option(flag="--impair-seed", type=int, help="impairment RNG seed"),
    "outages": Option(flag="--outage", type=Vector(2), repeat=True, metavar="START,DURATION",
                      unit="s", help="link loss: drop everything this side sends for DURATION "
                      "s, START s after its first datagram (repeatable)"),
})
SECURITY = "security (MAVLink 2 signing)"


@dataclass(kw_only=True)
class ServiceConfig:
    """The options of both services (see the module); a service's config adds its own."""

    tlog: str | None = option(None, metavar="FILE", help="record every frame both ways (tlog)")
    stats_json: str | None = option(None, metavar="FILE", help="write counters on exit")
    kernels: str = option(
        "compiled", choices=KERNELS,
        help="compiled (default): numba kernels, loaded from the cache; numpy: the numpy "
        "reference, same results to 1e-9, slower steps, no numba and no kernel cache (a "
        "service of about 100 MB less memory, for small computers)")
    busy_poll_us: float = option(
        0.0, type=number(0.0, MAX_BUSY_POLL_US), metavar="US", unit="us",
        help="before each blocking wait on the link, poll it without sleeping for up to US "
        "microseconds (default 0: never spin). For a service that owns a core (--cpu): it "
        "trades that core for a shorter wake-up")
    # None: not given (the bridge then scales by the vehicle's thrusters when it can); the scale
    # in force is manual_max
    manual_max_wrench: tuple[float, ...] | None = option(
        None, type=Vector(6), metavar="X,Y,Z,K,M,N", unit="N, N m", rule=ardusub.check_scale,
        help="ardusub: the wrench (N, N m) of a full MANUAL_CONTROL deflection per axis "
        "(default 800 N, 300 N m)")
    impairment: Impairment = nested(IMPAIRMENT)
    signing_key: str | None = option(
        None, metavar="FILE", group=SECURITY,
        help="32-byte key (raw or hex), mode 600: sign what we send, accept only correctly "
        "signed frames, refuse replays")
    insecure: bool = option(False, switch=True, group=SECURITY,
                            help="allow a non-loopback address without a signing key")

    @property
    def manual_max(self) -> tuple[float, ...]:
        """The MANUAL_CONTROL scale (N, N m per full deflection): given, or ArduSub's default."""
        return (ardusub.DEFAULT_MANUAL_MAX if self.manual_max_wrench is None
                else tuple(self.manual_max_wrench))


def add_impairment_args(p: argparse.ArgumentParser) -> None:
    """The link impairment's flags (as the services declare them)."""
    IMPAIRMENT.add_to(p)


def impairment_from(args: argparse.Namespace) -> Impairment:
    """The seeded :class:`~auv_hil.link.transport.impair.Impairment` the impairment flags
    describe."""
    return IMPAIRMENT.from_args(args)


def cpu_list(text: str) -> list[int]:
    try:
        cpus = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cpu must be comma-separated CPU numbers, got "
                                         f"{text!r}") from None
    if not cpus or any(c < 0 for c in cpus):
        raise argparse.ArgumentTypeError(f"--cpu must be CPU numbers >= 0, got {text!r}")
    return cpus


def add_cpu_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cpu", type=cpu_list, metavar="N[,N...]",
                   help="run this process (and the threads it starts) on these CPUs only")


def pin_cpus(cpus: list[int] | None) -> None:
    """Pin this process to ``cpus`` before any thread (Zenoh's) is started."""
    if not cpus:
        return
    allowed = os.sched_getaffinity(0)
    if not set(cpus) <= allowed:
        raise ConfigError(f"--cpu {','.join(map(str, cpus))}: this process may only use CPUs "
                          f"{sorted(allowed)}")
    os.sched_setaffinity(0, set(cpus))


def add_service_args(p: argparse.ArgumentParser, config: type) -> None:
    """A service's flags: one per option of its ``config`` class, then the process flags
    (logging, CPUs) and the configuration file."""
    add_options(p, config)
    p.add_argument("-v", "--verbose", action="store_true")
    add_cpu_arg(p)
    add_config_args(p)


def start_service(args: argparse.Namespace) -> None:
    """Logging and CPU pinning, before the service opens its link (and Zenoh its threads)."""
    setup_logging(args.verbose)
    pin_cpus(args.cpu)


def serve(name: str, cfg, service_cls, args: argparse.Namespace) -> int:
    """``--check-config``: validate ``cfg`` and say so; otherwise run the service until it ends
    or SIGINT/SIGTERM."""
    if args.check_config:
        print(f"auv-hil {name}: configuration OK: {cfg.check()}")
        return 0
    service_cls(cfg, StopFlag().install()).run()
    return 0
