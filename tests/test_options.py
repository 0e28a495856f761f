"""One declaration per service option: a config field with ``option()`` is the argparse flag,
the ``--config`` TOML key and the ``--check-config`` rule, and the services' flags all come
from their config classes."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys

import pytest

from auv_hil.cli import build_parser
from auv_hil.errors import ConfigError
from auv_hil.link.transport.impair import Impairment
from auv_hil.service.flags import ServiceConfig, positive
from auv_hil.service.options import (
    Vector,
    add_options,
    check_options,
    declared,
    from_args,
    option,
)
from auv_hil.service.svcconfig import add_config_args, file_args
from bridge.config import BridgeConfig
from bridge.operator import Envelope
from plant_sim.config import PlantConfig


def _small_gain(v: float) -> None:
    if v > 10.0:
        raise ConfigError(f"gain_db must be <= 10 dB, got {v}")


@dataclasses.dataclass(kw_only=True)
class _TestConfig(ServiceConfig):
    """A service of the test's own: one new field is the only edit."""

    gain_db: float = option(3.0, type=positive, unit="dB", rule=_small_gain,
                            help="a made-up gain (dB)")
    offset: tuple[float, ...] = option((0.0, 0.0), type=Vector(2), metavar="A,B",
                                       help="a made-up pair")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="t")
    add_options(p, _TestConfig)
    add_config_args(p)
    return p


def test_one_field_is_a_flag_a_toml_key_and_a_check(tmp_path):
    p = _parser()
    # the argparse option, typed by the declaration, its default the field's
    assert "--gain-db" in p.format_help() and "a made-up gain" in p.format_help()
    cfg = from_args(_TestConfig, p.parse_args(["--gain-db", "4.5", "--offset", "1,2"]))
    assert (cfg.gain_db, cfg.offset) == (4.5, (1.0, 2.0))
    assert from_args(_TestConfig, p.parse_args([])).gain_db == 3.0
    with pytest.raises(SystemExit):
        p.parse_args(["--gain-db", "-1"])
    # the TOML key: the flag's name in snake_case, checked by the same type
    f = tmp_path / "t.toml"
    f.write_text("gain_db = 2.5\noffset = [3, 4]\n")
    assert file_args(p, str(f), []) == ["--gain-db", "2.5", "--offset", "3.0,4.0"]
    f.write_text("gain_db = -2.5\n")
    with pytest.raises(ConfigError, match="key 'gain_db': expected a finite number > 0"):
        file_args(p, str(f), [])
    # the check rule, on a config built in code: the type's range, then the option's rule
    with pytest.raises(ConfigError, match="gain_db must be a finite number > 0 dB"):
        check_options(_TestConfig(gain_db=-1.0))
    with pytest.raises(ConfigError, match="gain_db must be <= 10 dB"):
        check_options(_TestConfig(gain_db=11.0))
    with pytest.raises(ConfigError, match="offset needs 2 finite values"):
        check_options(_TestConfig(offset=(1.0,)))
    check_options(_TestConfig())


@pytest.mark.parametrize("cmd, cls", [("plant", PlantConfig), ("bridge", BridgeConfig)])
def test_every_service_flag_is_a_declared_field(cmd, cls):
    sub = build_parser().subcommands[cmd]
    flags = {max(a.option_strings, key=len) for a in sub._actions if a.option_strings}
    process = {"--help", "--verbose", "--cpu", "--config", "--check-config"}
    want = set()
    for name, opt in declared(cls):
        opts = opt.options.items() if hasattr(opt, "options") else [(name, opt)]
        want |= {o.flag_for(n) for n, o in opts}
    assert flags - process == want


def test_defaults_from_the_command_line_equal_the_config_defaults():
    p = build_parser()
    plant = from_args(PlantConfig, p.parse_args(["plant", "--scenario", "no-current",
                                                  "--listen", "udp://127.0.0.1:9"]))
    assert plant == PlantConfig(scenario="no-current", listen="udp://127.0.0.1:9")
    assert (plant.clock, plant.command_timeout, plant.wait_for_controller,
            plant.manual_max_wrench) == ("lockstep", 0.5, True, None)
    assert plant.manual_max == (800.0, 800.0, 800.0, 300.0, 300.0, 300.0)
    bridge = from_args(BridgeConfig, p.parse_args(
        ["bridge", "--controller", "mpc1", "--scenario", "no-current", "--connect",
         "udp://127.0.0.1:9", "--autopilot", "ardusub", "--no-arm",
         "--manual-max-wrench", "1,2,3,4,5,6", "--operator-envelope", "200,20"]))
    assert bridge.clock == "realtime" and bridge.arm is False
    assert bridge.ardusub_options().manual_max_given
    assert bridge.operator_envelope == Envelope(x=200.0, y=200.0, z_max=20.0)
    assert bridge.ardusub_options().manual_max == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def test_operator_envelope_from_a_file(tmp_path):
    p = build_parser()
    sub = p.subcommands["bridge"]
    f = tmp_path / "b.toml"
    f.write_text("operator_envelope = [3, 3, 1, 1.5]\n")
    args = sub.parse_args(["--controller", "mpc1", "--scenario", "no-current", "--connect",
                           "udp://127.0.0.1:9", *file_args(sub, str(f), [])])
    assert from_args(BridgeConfig, args).operator_envelope == Envelope(
        x=3.0, y=3.0, z_min=-1.0, z_max=1.0, yaw=1.5, depth=False)
    f.write_text("operator_envelope = 200\n")     # one number: the XY form
    args = sub.parse_args(["--controller", "mpc1", "--scenario", "no-current", "--connect",
                           "udp://127.0.0.1:9", *file_args(sub, str(f), [])])
    assert from_args(BridgeConfig, args).operator_envelope == Envelope(x=200.0, y=200.0)
    f.write_text("operator_envelope = [3, 3, 1]\n")
    with pytest.raises(ConfigError, match="--operator-envelope must be 1, 2 or 4"):
        file_args(sub, str(f), [])


@pytest.mark.parametrize("value, needle", [
    ("0", "argument --operator-envelope: operator envelope needs finite bounds"),
    ("10,-2", "z from 0 to -2"),
    ("1,2,3", "--operator-envelope must be 1, 2 or 4"),
    ("wide", "--operator-envelope must be 1, 2 or 4"),
])
def test_bad_operator_envelope_is_one_line_exit_2(value, needle):
    r = subprocess.run([sys.executable, "-m", "auv_hil.cli", "bridge", "--controller", "mpc1",
                        "--scenario", "no-current", "--connect", "udp://127.0.0.1:9",
                        "--operator-envelope", value, "--check-config"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_check_rules_name_the_field():
    with pytest.raises(ConfigError, match="kernels must be one of"):
        PlantConfig(scenario="x", listen="udp://127.0.0.1:9", kernels="gpu").validate()
    with pytest.raises(ConfigError, match="max_wrench entries must be > 0"):
        PlantConfig(scenario="x", listen="udp://127.0.0.1:9",
                    max_wrench=(1.0, 1.0, 0.0, 1.0, 1.0, 1.0)).validate()
    with pytest.raises(ConfigError, match="real time only"):
        PlantConfig(scenario="x", listen="udp://127.0.0.1:9", profile="ardusub",
                    clock="lockstep").validate()
    with pytest.raises(ConfigError, match="operator_envelope must be of type Envelope"):
        BridgeConfig(controller="mpc1", connect="udp://127.0.0.1:9", scenario="x",
                     operator_envelope=(3.0, 3.0, 1.0, 1.5)).validate()
    with pytest.raises(ConfigError, match="impairment.loss must be a finite number >= 0 and <= 1"):
        PlantConfig(scenario="x", listen="udp://127.0.0.1:9",
                    impairment=Impairment(loss=1.5)).validate()
    with pytest.raises(ConfigError, match=r"impairment.outages needs 2 finite values \(s\)"):
        PlantConfig(scenario="x", listen="udp://127.0.0.1:9",
                    impairment=Impairment(outages=((1.0,),))).validate()
    with pytest.raises(ConfigError, match="the ground-station link is udp"):
        BridgeConfig(controller="mpc1", connect="udp://127.0.0.1:9", scenario="x",
                     gcs="tcp://h:1").validate()
