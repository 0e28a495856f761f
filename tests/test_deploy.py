"""Deployment: the systemd units verify, the installer keeps an operator's files, and the
services speak sd_notify from their control loops (READY, periodic WATCHDOG, STATUS; the
watchdog stops when the loop hangs)."""

from __future__ import annotations

import configparser
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_hil.errors import ConfigError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.service.deploy import CONFIGS, UNITS, install
from auv_hil.service.sdnotify import Notifier

SRC = Path(__file__).resolve().parent.parent / "systemd"


@pytest.fixture
def installed(tmp_path):
    etc, units = tmp_path / "etc", tmp_path / "units"
    done = install(sys.prefix, str(etc), str(units), SRC)
    return etc, units, done


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_units_verify(installed):
    _etc, units, _ = installed
    r = subprocess.run(["systemd-analyze", "verify", *(str(units / u) for u in UNITS)],
                       capture_output=True, text=True, timeout=60)
    # verify exits 0 on mere warnings (an unknown directive, say): demand silence too
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", r.stdout + r.stderr


def test_units_ask_for_supervision_and_hardening(installed):
    _etc, units, _ = installed
    for name in UNITS:
        cp = configparser.ConfigParser(strict=False, interpolation=None)
        cp.optionxform = str
        cp.read(units / name)
        s = cp["Service"]
        assert s["Type"] == "notify" and s["WatchdogSec"] == "5s"
        assert s["Restart"] == "on-failure" and s["DynamicUser"] == "yes"
        for key, want in (("ProtectSystem", "strict"), ("NoNewPrivileges", "yes"),
                          ("PrivateTmp", "yes"), ("ProtectHome", "yes"),
                          ("CapabilityBoundingSet", "")):
            assert s[key] == want, (name, key)
        assert set(s["RestrictAddressFamilies"].split()) <= {"AF_UNIX", "AF_INET", "AF_INET6",
                                                              "AF_NETLINK"}
        assert s["ExecStart"].startswith(f"{sys.prefix}/bin/auv-hil ")


def test_install_keeps_existing_configs_and_makes_a_private_key(tmp_path):
    etc = tmp_path / "etc"
    etc.mkdir()
    (etc / "bridge.toml").write_text("# mine\n")
    done = install(sys.prefix, str(etc), str(tmp_path / "units"), SRC)
    assert (etc / "bridge.toml").read_text() == "# mine\n"
    assert str(etc / "bridge.toml") not in done and str(etc / "plant.toml") in done
    key = etc / "signing.key"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(key.read_text().strip()) == 64
    before = key.read_text()
    install(sys.prefix, str(etc), str(tmp_path / "units"), SRC)
    assert key.read_text() == before          # a second install never replaces the key
    with pytest.raises(ConfigError, match="not an executable"):
        install(str(tmp_path / "nowhere"), str(etc), str(tmp_path / "units"), SRC)


@pytest.mark.slow
def test_example_configs_check(installed):
    """The shipped configs validate; the key path systemd would hand over is replaced by a flag
    (the command line wins over the file)."""
    etc, _units, _ = installed
    for name in CONFIGS:
        svc = name.split(".")[0]
        r = subprocess.run(service_cmd(svc, "--config", str(etc / name), "--check-config",
                                "--signing-key", str(etc / "signing.key"), "--stats-json",
                                str(etc / "s.json")),
                           env=service_env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert "configuration OK" in r.stdout and "signed" in r.stdout


# -- sd_notify ----------------------------------------------------------------------------------
def test_notifier_protocol(tmp_path):
    path = tmp_path / "n.sock"
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(str(path))
    rx.settimeout(1.0)
    n = Notifier({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "200000"}, status_period=0.0)
    assert n.watchdog_period == pytest.approx(0.1)
    n.ready("up")
    assert rx.recv(4096).decode().split("\n") == ["READY=1", f"MAINPID={os.getpid()}",
                                                   "STATUS=up"]
    n.tick(lambda: "k=1")
    assert rx.recv(4096) == b"WATCHDOG=1\nSTATUS=k=1"
    n.tick()                                  # within the half period: nothing to say
    time.sleep(0.11)
    n.tick()
    assert rx.recv(4096) == b"WATCHDOG=1"
    # the abstract namespace, and a watchdog meant for another process
    name = f"auv-hil-test-{os.getpid()}"
    ab = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    ab.bind("\0" + name)
    ab.settimeout(1.0)
    n2 = Notifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "200000",
                   "WATCHDOG_PID": "1"})
    assert n2.watchdog_period is None
    n2.stopping("bye")
    assert ab.recv(4096) == b"STOPPING=1\nSTATUS=bye"
    assert not Notifier({}).active            # outside systemd: silent no-op
    Notifier({}).tick(lambda: "x")
    # a socket that is gone is counted, not raised
    rx.close()
    path.unlink()
    n.ready()
    assert n.errors == 1


class _Listener:
    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.setblocking(False)
        self.path = path
        self.msgs: list[tuple[float, str]] = []

    def drain(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            now = time.monotonic()
            self.msgs += [(now, line) for line in data.decode().split("\n")]

    def times(self, line: str) -> list[float]:
        return [t for t, m in self.msgs if m == line]

    def status(self) -> list[str]:
        return [m[7:] for _t, m in self.msgs if m.startswith("STATUS=")]


@pytest.mark.slow
def test_services_notify_and_a_hung_loop_stops_the_watchdog(tmp_path):
    port = free_port()
    url = f"udp://127.0.0.1:{port}"
    lp, lb = _Listener(tmp_path / "plant.sock"), _Listener(tmp_path / "bridge.sock")
    procs = []
    for listener, args in (
            (lp, ["plant", "--scenario", "max-current", "--clock", "realtime", "--listen", url,
                  "--duration", "30"]),
            # at vehicle time 3 s the control loop blocks for a minute
            (lb, ["bridge", "--controller", "mpc1-robust", "--scenario", "max-current",
                  "--clock", "realtime", "--connect", url, "--inject-slow-step", "3,1,60000"])):
        env = service_env() | {"NOTIFY_SOCKET": str(listener.path), "WATCHDOG_USEC": "2000000"}
        procs.append(subprocess.Popen(service_cmd(*args), env=env, stderr=subprocess.PIPE,
                                      text=True))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:       # until the plant's clock reaches 9 s
            time.sleep(0.05)
            lp.drain()
            lb.drain()
            st = lp.status()
            if st and "t=" in st[-1] and float(st[-1].split("t=")[1].split("s")[0]) >= 9.0:
                break
        else:
            pytest.fail("the plant's clock never reached 9 s")
        end = time.monotonic()
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.communicate(timeout=5)
            except subprocess.TimeoutExpired:   # the hung bridge: that is the point
                p.kill()
                p.communicate()
    # WATCHDOG_USEC = 2 s: systemd would kill a service whose pings are 2 s apart. The loops
    # ping every second; the margins are the watchdog's own, not a performance goal.
    for lst, word in ((lp, "cmds accepted"), (lb, "cmds sent")):
        assert lst.msgs[0][1] == "READY=1"
        assert len(lst.times("WATCHDOG=1")) >= 2
        assert lst.status() and all(word in s for s in lst.status())
    # the plant's loop kept the watchdog fed to the end ...
    wp = lp.times("WATCHDOG=1")
    assert len(wp) >= 5
    assert max(b - a for a, b in zip(wp, wp[1:], strict=False)) < 2.0 and end - wp[-1] < 2.0
    # ... the bridge's, fed before the hang (vehicle time 3 s), starved after it: systemd would
    # have restarted the bridge (silence of twice the watchdog interval)
    wb = lb.times("WATCHDOG=1")
    assert max(b - a for a, b in zip(wb, wb[1:], strict=False)) < 2.0
    assert end - wb[-1] > 4.0
    # and with no commands, the plant said so in its status
    assert any("FAILSAFE" in s for s in lp.status())
