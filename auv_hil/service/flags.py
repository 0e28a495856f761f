"""What the service subcommands share: flag groups (impairment, security, ArduSub scaling, CPU
pinning, the configuration file), the clock default, start-up and ``--check-config``."""

from __future__ import annotations

import argparse

from auv_hil.service.svcconfig import add_config_args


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
nonneg = number(0.0)
KERNELS = ("compiled", "numpy")
fraction = number(0.0, 1.0)


def add_impairment_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("link impairment (seeded; applied to what this side sends)")
    g.add_argument("--latency-ms", type=nonneg, default=0.0, help="one-way delay (ms)")
    g.add_argument("--jitter-ms", type=nonneg, default=0.0, help="delay std. deviation (ms)")
    g.add_argument("--loss", type=fraction, default=0.0, help="drop probability, 0..1")
    g.add_argument("--reorder", type=fraction, default=0.0,
                   help="probability a datagram is held back so later ones overtake it")
    g.add_argument("--impair-seed", type=int, default=0, help="impairment RNG seed")
    g.add_argument("--outage", action="append", default=[], type=floats(2, "--outage"),
                   metavar="START,DURATION",
                   help="link loss: drop everything this side sends for DURATION s, START s "
                   "after its first datagram (repeatable)")


def add_security_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("security (MAVLink 2 signing)")
    g.add_argument("--signing-key", metavar="FILE",
                   help="32-byte key (raw or hex), mode 600: sign what we send, accept only "
                   "correctly signed frames, refuse replays")
    g.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback address without a signing key")


def add_manual_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--manual-max-wrench", type=floats(6, "--manual-max-wrench"),
                   metavar="X,Y,Z,K,M,N",
                   help="ardusub: the wrench (N, N m) of a full MANUAL_CONTROL deflection per "
                   "axis (default 800 N, 300 N m)")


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
    import os

    from auv_hil.errors import ConfigError
    if not cpus:
        return
    allowed = os.sched_getaffinity(0)
    if not set(cpus) <= allowed:
        raise ConfigError(f"--cpu {','.join(map(str, cpus))}: this process may only use CPUs "
                          f"{sorted(allowed)}")
    os.sched_setaffinity(0, set(cpus))


def clock_for(args: argparse.Namespace, realtime_only: bool) -> str:
    """The clock a service runs: ``--clock`` if given, else lockstep (real time for ArduSub,
    which cannot step on our frames); ConfigError for lockstep with ArduSub."""
    if args.clock is None:
        return "realtime" if realtime_only else "lockstep"
    if realtime_only:
        from auv_hil.link.wire.ardusub import require_realtime
        require_realtime(args.clock)
    return args.clock


def manual_max_from(args: argparse.Namespace) -> tuple[float, ...]:
    """The MANUAL_CONTROL scale: ``--manual-max-wrench``, else the ArduSub link's default."""
    from auv_hil.link.wire.ardusub import DEFAULT_MANUAL_MAX
    return tuple(args.manual_max_wrench or DEFAULT_MANUAL_MAX)


def impairment_from(args: argparse.Namespace):
    """The seeded :class:`~auv_hil.link.transport.impair.Impairment` the impairment flags
    describe."""
    from auv_hil.link.transport.impair import Impairment
    return Impairment(args.latency_ms, args.jitter_ms, args.loss, args.reorder, args.impair_seed,
                      tuple(tuple(o) for o in args.outage))


def add_service_args(p: argparse.ArgumentParser) -> None:
    """The flags ``plant`` and ``bridge`` share: logging, CPUs, busy-poll, the ArduSub scale,
    impairment, signing, and the configuration file."""
    from auv_hil.link.endpoint import MAX_BUSY_POLL_US
    p.add_argument("-v", "--verbose", action="store_true")
    add_cpu_arg(p)
    p.add_argument("--kernels", choices=KERNELS, default="compiled",
                   help="compiled (default): numba kernels, loaded from the cache; numpy: the "
                   "numpy reference, same results to 1e-9, slower steps, no numba and no "
                   "kernel cache (a service of about 100 MB less memory, for small computers)")
    p.add_argument("--busy-poll-us", type=number(0.0, MAX_BUSY_POLL_US), default=0.0,
                   metavar="US", help="before each blocking wait on the link, poll it without "
                   "sleeping for up to US microseconds (default 0: never spin). For a service "
                   "that owns a core (--cpu): it trades that core for a shorter wake-up")
    add_manual_args(p)
    add_impairment_args(p)
    add_security_args(p)
    add_config_args(p)


def start_service(args: argparse.Namespace) -> None:
    """Logging and CPU pinning, before the service opens its link (and Zenoh its threads)."""
    from auv_hil.service.runtime import setup_logging
    setup_logging(args.verbose)
    pin_cpus(args.cpu)


def serve(name: str, cfg, service_cls, args: argparse.Namespace) -> int:
    """``--check-config``: validate ``cfg`` and say so; otherwise run the service until it ends
    or SIGINT/SIGTERM."""
    from auv_hil.service.runtime import StopFlag
    if args.check_config:
        print(f"auv-hil {name}: configuration OK: {cfg.check()}")
        return 0
    service_cls(cfg, StopFlag().install()).run()
    return 0
