"""Service configuration files: every flag from TOML, the command line wins, errors name the
file and the key, ``--check-config`` validates without opening the link."""

from __future__ import annotations

import socket
import subprocess

import pytest

from auv_hil.cli import build_parser
from auv_hil.errors import ConfigError
from auv_hil.harness.procs import service_cmd, service_env
from auv_hil.service.svcconfig import expand_config

BRIDGE = """
controller = "mpc1-robust"
connect = "udp://127.0.0.1:14550"
scenario = "max-current"
clock = "realtime"
latency_ms = 5
loss = 0.1
manual_max_wrench = [400, 400, 400, 100, 100, 100]
outage = [[5.0, 1.0], [9, 2]]
verbose = true
"""


def _parse(tmp_path, text: str, *argv: str, cmd: str = "bridge"):
    f = tmp_path / "svc.toml"
    f.write_text(text)
    p = build_parser()
    return p.parse_args(expand_config(p.subcommands, [cmd, "--config", str(f), *argv]))


def test_every_kind_of_flag_from_the_file(tmp_path):
    a = _parse(tmp_path, BRIDGE)
    assert (a.controller, a.connect, a.scenario, a.clock) == (
        "mpc1-robust", "udp://127.0.0.1:14550", "max-current", "realtime")
    assert a.latency_ms == 5.0 and a.loss == 0.1 and a.verbose is True
    assert a.manual_max_wrench == [400.0, 400.0, 400.0, 100.0, 100.0, 100.0]
    assert a.outage == [[5.0, 1.0], [9.0, 2.0]]


def test_the_command_line_wins(tmp_path):
    a = _parse(tmp_path, BRIDGE, "--controller", "mpc2", "--latency-ms=7",
               "--outage", "1,1")
    assert a.controller == "mpc2" and a.latency_ms == 7.0
    assert a.outage == [[1.0, 1.0]]            # a repeatable flag replaces the file's list
    assert a.loss == 0.1                       # what the command line does not say: the file


def test_a_file_can_supply_the_required_flags_of_the_plant(tmp_path):
    a = _parse(tmp_path, 'scenario = "no-current"\nlisten = "udp://127.0.0.1:9"\n'
               "duration = 12.5\nsysid = 3\n", cmd="plant")
    assert (a.scenario, a.listen, a.duration, a.sysid) == ("no-current", "udp://127.0.0.1:9",
                                                           12.5, 3)


@pytest.mark.parametrize("line, what", [
    ("bogus = 1", "key 'bogus': unknown key"),
    ('latency_ms = "5"', "key 'latency_ms': expected a number"),
    ("latency_ms = -1", "key 'latency_ms': expected a finite number >= 0"),
    ("loss = 1.5", "key 'loss': expected a finite number >= 0 and <= 1"),
    ('verbose = "yes"', "key 'verbose': expected true or false"),
    ('clock = "fast"', "key 'clock': 'fast' is not one of"),
    ("controller = 1", "key 'controller': expected a string"),
    ("target_system = 1.5", "key 'target_system': expected an integer"),
    ("manual_max_wrench = [1, 2, 3]", "key 'manual_max_wrench': --manual-max-wrench must be 6"),
    ("outage = [1.0, 2.0]", r"key 'outage\[0\]': expected an array of 2 numbers"),
    ("outage = [[1.0, 2.0]", "not valid TOML"),
    ("config = 'x.toml'", "key 'config': unknown key"),
])
def test_errors_name_the_file_and_the_key(tmp_path, line, what):
    with pytest.raises(ConfigError, match=what) as exc:
        _parse(tmp_path, f'scenario = "max-current"\n{line}\n')
    assert "svc.toml" in str(exc.value)


def test_missing_file(tmp_path):
    p = build_parser()
    with pytest.raises(ConfigError, match="not found"):
        expand_config(p.subcommands, ["plant", "--config", str(tmp_path / "none.toml")])


def _run(*args):
    return subprocess.run(service_cmd(*args), env=service_env(), capture_output=True, text=True,
                          timeout=120)


@pytest.mark.slow
def test_check_config_validates_without_opening_the_link(tmp_path):
    # the port is taken: a service would fail to bind, --check-config must not even try
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        f = tmp_path / "plant.toml"
        f.write_text(f'scenario = "max-current"\nlisten = "udp://127.0.0.1:{port}"\n'
                     'clock = "realtime"\nprofile = "ardusub"\n')
        r = _run("plant", "--config", str(f), "--check-config")
        assert r.returncode == 0, r.stderr
        assert "configuration OK" in r.stdout and "profile ardusub" in r.stdout
    # what only a full check sees: a missing scenario, an exposed address, an output directory
    for extra, what in ((["--scenario", "nope"], "unknown scenario 'nope'"),
                        (["--listen", "udp://0.0.0.0:5000"], "without --signing-key"),
                        (["--stats-json", str(tmp_path / "no" / "s.json")], "does not exist"),
                        (["--clock", "lockstep"], "real time only")):
        r = _run("plant", "--config", str(f), "--check-config", *extra)
        assert r.returncode == 2 and what in r.stderr, (extra, r.stderr)
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "max-current"\nlisten = 5\n')
    r = _run("plant", "--config", str(bad), "--check-config")
    assert r.returncode == 2 and "bad.toml: key 'listen': expected a string" in r.stderr
