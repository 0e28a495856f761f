"""Process helpers for the harnesses and the tests: free loopback ports, the command line and
environment of a child service, and the controller's hello to a plant."""

from __future__ import annotations

import os
import socket
import sys

from auv_hil import BLAS_THREAD_VARS
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as M


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A currently free port on 127.0.0.1 (UDP for udp://, TCP for zenoh://)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hello_plant(sock: socket.socket, codec, port: int, tries: int = 100) -> bool:
    """Send controller heartbeats from ``sock`` (timeout set) to a plant on 127.0.0.1:``port``
    until it answers (with the state of frame 0): we are then its peer. False if it never did."""
    for _ in range(tries):
        sock.sendto(codec.pack(M.heartbeat(d.MAV_TYPE_ONBOARD_CONTROLLER)), ("127.0.0.1", port))
        try:
            sock.recvfrom(65535)
            return True
        except (TimeoutError, ConnectionRefusedError):
            continue
    return False


def service_cmd(*args: str) -> list[str]:
    """The command line of ``auv-hil ARGS...`` run by this interpreter."""
    return [sys.executable, "-m", "auv_hil.cli", *args]


def lockstep_cpu() -> int:
    """The CPU a lockstep session's two services share.

    Lockstep frames alternate strictly (the plant waits while the bridge computes, and the other
    way round), so two cores buy no parallelism. On one core, each hand-over finds the other
    process runnable at once: no cross-core wake-up, and the CPU never idles (an idle virtual
    CPU tends to lose its caches). Figures: docs/performance.md."""
    return max(os.sched_getaffinity(0))


def service_env() -> dict[str, str]:
    """This process's environment for a child service, BLAS pinned to one thread."""
    env = dict(os.environ)
    for var in BLAS_THREAD_VARS:
        env[var] = "1"
    return env
