"""The processes of a firmware-in-the-loop session (``ardusub_sitl``): which CPU each runs on,
the sd_notify socket that says when a service is ready, the tail of a service's log for an
error message, and ending a process that may ignore SIGTERM."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

from auv_hil.errors import ServiceError


def default_cpus() -> tuple[int, int]:
    """(the physics' CPU: firmware and plant, the bridge's CPU)."""
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[-1], cpus[0]


def pin_to(cpu: int):
    return lambda: os.sched_setaffinity(0, {cpu})


class NotifySocket(threading.Thread):
    """An sd_notify socket for the services started here, drained all the time (a full
    datagram queue would block their STATUS= sends): which MAINPIDs said READY=1."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True, name="ardusub-notify")
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.ready_pids: set[int] = set()
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65535).decode(errors="replace")
            except (TimeoutError, OSError):
                continue
            fields = dict(line.split("=", 1) for line in data.splitlines() if "=" in line)
            if fields.get("READY") == "1" and fields.get("MAINPID", "").isdigit():
                self.ready_pids.add(int(fields["MAINPID"]))

    def wait_ready(self, proc: subprocess.Popen, what: str, limit: float) -> None:
        """Until ``proc`` says READY=1 (a service loads its compiled kernels first)."""
        end = time.monotonic() + limit
        while proc.pid not in self.ready_pids:
            if proc.poll() is not None:
                raise ServiceError(f"ardusub sitl: the {what} exited ({proc.returncode}) "
                                   f"before it was ready: {log_tail(proc)}")
            if time.monotonic() > end:
                raise ServiceError(f"ardusub sitl: the {what} was not ready within "
                                   f"{limit:.0f} s")
            time.sleep(0.05)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self.sock.close()


def log_tail(proc: subprocess.Popen, path: Path | None = None) -> str:
    p = path or getattr(proc, "log_path", None)
    if p is None or not Path(p).exists():
        return ""
    return " | ".join(Path(p).read_text(errors="replace").strip().splitlines()[-6:])


def end_process(proc: subprocess.Popen | None, grace: float = 5.0) -> None:
    """SIGTERM, then SIGKILL after ``grace`` s (a SITL that lost its physics ignores SIGTERM)."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
