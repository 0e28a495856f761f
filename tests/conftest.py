"""Shared fixtures: the two vehicle models, a session-wide cache of closed-loop comparisons,
shortened copies of the built-in scenarios, and child services watched through readiness signals
instead of fixed sleeps.

Tiers: ``make test`` (CI) runs everything; ``make check`` runs ``-m "not slow"``. A test is
``slow`` when it runs a real-time scenario, several service processes, a campaign or a long
search; the fast tier still covers the model, the controllers, the wire, the configuration and
one short lockstep round trip through the two services.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import auv_hil  # noqa: F401  (pins BLAS threads before numpy loads)
from auv_hil.harness.procs import service_cmd, service_env  # noqa: E402
from auv_hil.model.dynamics import Model  # noqa: E402
from auv_hil.model.tomlcheck import data_file  # noqa: E402
from auv_hil.model.vehicle import load_vehicle  # noqa: E402

# How long a service may take to come up: a clean clone compiles the numba kernels first (the
# bridge compiles every controller before it says READY), on a busy 2-core machine.
STARTUP_S = 180.0


@pytest.fixture(scope="session")
def naminow() -> Model:
    return Model.from_vehicle(load_vehicle("naminow-d"))


@pytest.fixture(scope="session")
def remus() -> Model:
    return Model.from_vehicle(load_vehicle("remus100"))


@pytest.fixture(scope="session")
def bluerov() -> Model:
    """The BlueROV2 Heavy: the vehicle with linear damping and thrusters."""
    return Model.from_vehicle(load_vehicle("bluerov2-heavy"))


@pytest.fixture(scope="session")
def comparisons():
    """compare() of all three controllers on both built-in scenarios, computed once."""
    from auv_hil.offline.compare import compare
    return {sc: compare(sc, ["mpc1", "mpc2", "mpc3"]) for sc in ("no-current", "max-current")}


# -- shortened scenarios ------------------------------------------------------------------------
def write_scenario(directory: Path, base: str, duration_s: float) -> Path:
    """A copy of the built-in scenario ``base`` that ends at ``duration_s`` (same vehicle,
    reference schedule, current, INS and seed) as ``directory/<base>-<duration>s.toml``."""
    text = data_file("scenarios", base).read_text()
    new, n = re.subn(r"(?m)^duration_s\s*=\s*[0-9.]+", f"duration_s = {duration_s!r}", text)
    assert n == 1, f"no duration_s in scenario {base!r}"
    new = re.sub(r'(?m)^name\s*=\s*"[^"]*"', f'name = "{base}-{duration_s:g}s"', new)
    path = directory / f"{base}-{duration_s:g}s.toml"
    path.write_text(new)
    return path


@pytest.fixture
def short_scenario(tmp_path) -> Callable[[str, float], Path]:
    """``short_scenario("max-current", 20.0)``: the path of a shortened copy (see
    :func:`write_scenario`). Its reference step (7.5 s) and the settling after it are kept: MPC1
    is within 5 mm of the reference from t = 15.6 s on under max-current."""
    return lambda base, duration_s: write_scenario(tmp_path, base, duration_s)


# -- child services -----------------------------------------------------------------------------
_ids = itertools.count()


class Service:
    """One ``auv-hil`` service in a child process: stderr to a file (read back on failure) and
    sd_notify (READY / STATUS, as under systemd) to an abstract socket of ours, so a test can wait
    for what it needs -- the service up, N commands sent -- instead of sleeping."""

    def __init__(self, name: str, args: tuple[str, ...], workdir: Path,
                 env: dict[str, str] | None = None) -> None:
        self.name = name
        self.err_path = workdir / f"{name}.stderr"
        self._err = open(self.err_path, "w")  # noqa: SIM115  (closed in close())
        addr = f"auv-hil-test-{os.getpid()}-{next(_ids)}"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + addr)
        self.sock.settimeout(0.2)
        self.ready = False
        self.status = ""
        self._closed = False
        # read all the time: the services' sd_notify send blocks once a few datagrams queue up
        # (net.unix.max_dgram_qlen), which would stall their control loops
        self._reader = threading.Thread(target=self._read, name=f"notify-{name}", daemon=True)
        self._reader.start()
        self.proc = subprocess.Popen(service_cmd(*args), stderr=self._err, text=True,
                                     env=service_env() | {"NOTIFY_SOCKET": "@" + addr}
                                     | (env or {}))

    # what the service said
    def _read(self) -> None:
        while not self._closed:
            try:
                data = self.sock.recv(65535).decode()
            except TimeoutError:
                continue
            except OSError:
                return
            for line in data.split("\n"):
                if line == "READY=1":
                    self.ready = True
                elif line.startswith("STATUS="):
                    self.status = line[7:]

    def counter(self, label: str) -> int:
        """A counter of the last STATUS= line, e.g. ``counter("cmds sent")`` (0 if not yet)."""
        m = re.search(rf"{re.escape(label)} (\d+)", self.status)
        return int(m.group(1)) if m else 0

    def stderr(self, tail: int = 4000) -> str:
        self._err.flush()
        return self.err_path.read_text()[-tail:]

    def describe(self) -> str:
        rc = self.proc.poll()
        state = "running" if rc is None else f"exited with {rc}"
        return (f"{self.name} ({state}; last STATUS: {self.status or '-'}); stderr:\n"
                f"{self.stderr().strip() or '(empty)'}")

    # control
    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} did not exit within {timeout:.0f} s\n{self.describe()}")

    def stop(self, timeout: float = 20.0) -> int:
        """SIGTERM (stats are written on the way out), SIGKILL if it does not go."""
        self.signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"{self.name} ignored SIGTERM for {timeout:.0f} s\n{self.describe()}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._closed = True
        self._reader.join(timeout=1.0)
        self.sock.close()
        self._err.close()


class Services:
    """Spawns services for one test and ends whatever is still running when the test ends."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.all: list[Service] = []

    def spawn(self, name: str, *args: str, env: dict[str, str] | None = None) -> Service:
        s = Service(name, args, self.workdir, env)
        self.all.append(s)
        return s

    def wait_until(self, cond: Callable[[], bool], what: str, timeout: float = STARTUP_S,
                   alive: tuple[Service, ...] | None = None) -> None:
        """Poll ``cond`` until true; fail naming ``what`` and every service's stderr when the
        deadline passes or one of ``alive`` (default: all running ones) exits first."""
        alive = tuple(s for s in self.all if s.proc.poll() is None) if alive is None else alive
        deadline = time.monotonic() + timeout
        while True:
            if cond():
                return
            dead = [s for s in alive if s.proc.poll() is not None]
            if dead or time.monotonic() > deadline:
                why = (f"{', '.join(s.name for s in dead)} exited" if dead
                       else f"not within {timeout:.0f} s")
                pytest.fail(f"waiting for {what}: {why}\n\n"
                            + "\n\n".join(s.describe() for s in self.all))
            time.sleep(0.05)

    def wait_ready_file(self, path: Path, svc: Service, timeout: float = STARTUP_S) -> float:
        """Wait for ``svc`` to write its ``--ready-file`` (the plant: its real-time clock started,
        so the controller is commanding); returns the wall time (time.time()) it started."""
        self.wait_until(lambda: path.exists() and path.read_text().strip() != "",
                        f"{svc.name} to write its ready file {path.name}", timeout)
        return float(path.read_text())

    def close(self) -> None:
        for s in self.all:
            s.signal(signal.SIGTERM)
        for s in self.all:
            try:
                s.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            s.close()


@pytest.fixture
def services(tmp_path):
    s = Services(tmp_path)
    yield s
    s.close()
