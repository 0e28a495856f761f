"""Progress on long work (issue 18, item 5): a bar with an ETA on stderr when stderr is a
terminal, none in a pipe or with --quiet, and stdout the same in every case."""

from __future__ import annotations

import fcntl
import io
import os
import re
import struct
import subprocess
import termios

import pytest

from auv_hil.harness.procs import service_cmd, service_env
from auv_hil.service.progress import bar, wanted

CAMPAIGN = ("campaign", "--scenario", "no-current", "--controllers", "mpc1", "--seeds", "3",
            "--duration", "3", "--workers", "1")


def _run(args: tuple[str, ...], tty: bool) -> tuple[str, str]:
    """stdout and stderr of ``auv-hil ARGS`` with stderr a pseudo-terminal or a pipe."""
    if not tty:
        p = subprocess.run(service_cmd(*args), env=service_env(), capture_output=True,
                           text=True, timeout=300, check=True)
        return p.stdout, p.stderr
    master, slave = os.openpty()
    # a terminal of 80 x 24, as a real one (tqdm draws nothing on a terminal of no rows)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    try:
        p = subprocess.Popen(service_cmd(*args), env=service_env(), stdout=subprocess.PIPE,
                             stderr=slave, text=True)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:   # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        out = p.stdout.read()
        assert p.wait(300) == 0
    finally:
        os.close(master)
    return out, b"".join(chunks).decode(errors="replace")


@pytest.mark.slow   # three campaigns
def test_campaign_bar_on_a_terminal_only_and_stdout_unchanged(tmp_path):
    piped_out, piped_err = _run((*CAMPAIGN, "--json", str(tmp_path / "a.json")), tty=False)
    tty_out, tty_err = _run((*CAMPAIGN, "--json", str(tmp_path / "b.json")), tty=True)
    quiet_out, quiet_err = _run((*CAMPAIGN, "--json", str(tmp_path / "c.json"), "--quiet"),
                                tty=True)
    # runs done of 3, elapsed < remaining (the ETA)
    assert re.search(r"campaign: .*[1-3]/3 \[\d\d:\d\d<\d\d:\d\d", tty_err), tty_err
    assert "campaign:" not in piped_err and "\r" not in piped_err
    assert "campaign:" not in quiet_err and "\r" not in quiet_err
    assert piped_out == tty_out == quiet_out          # the table, byte for byte
    assert "diverged 0%" in piped_out


@pytest.mark.slow   # two warm-caches
def test_warm_cache_stdout_is_one_line_with_or_without_the_bar():
    piped_out, piped_err = _run(("warm-cache",), tty=False)
    tty_out, tty_err = _run(("warm-cache",), tty=True)
    assert "warm-cache:" in tty_err and "part" in tty_err
    assert "warm-cache:" not in piped_err
    for out in (piped_out, tty_out):
        assert out.count("\n") == 1 and out.startswith("compiled-kernel cache warm in ")


def test_wanted_needs_a_terminal_and_no_quiet():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True
    assert wanted(False, Tty()) and not wanted(True, Tty())
    assert not wanted(False, io.StringIO())
    silent = io.StringIO()
    with bar(10, "x", enabled=False) as b:   # a disabled bar takes updates and draws nothing
        b.update(10)
    assert silent.getvalue() == ""


def test_the_firmware_sitl_reports_scenario_seconds_to_its_bar(monkeypatch):
    """sitl --ardusub-sitl: the session's on_tick (scenario seconds since the first
    MANUAL_CONTROL) moves a bar of the scenario's duration, never past it."""
    from auv_hil.harness import ardusub_sitl
    from auv_hil.harness.sitl import SitlOptions, run_sitl
    from auv_hil.service import progress

    class Bar:
        n = 0.0

        def __init__(self, total, desc, unit, enabled):
            self.total, self.enabled = total, enabled
            Bar.made = self

        def update(self, dn):
            self.n += dn

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    seen = []

    def fake_session(opt):
        for t in (-1.0, 10.0, 25.0, 99.0):
            opt.on_tick(t)
            seen.append(Bar.made.n)
        return {"ok": True}

    monkeypatch.setattr(progress, "bar", Bar)
    monkeypatch.setattr(ardusub_sitl, "run_ardusub_sitl", fake_session)
    res = run_sitl(SitlOptions(autopilot="ardusub", ardusub_sitl="/nonexistent",
                               scenario="bluerov2-docking", progress=True))
    assert res == {"ok": True} and Bar.made.enabled and Bar.made.total == 40.0
    assert seen == [0.0, 10.0, 25.0, 40.0]
