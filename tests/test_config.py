"""Malformed vehicle and scenario files, and bad CLI input, fail with messages naming the fault."""

from __future__ import annotations

import subprocess
import sys

import pytest

from auv_hil.errors import ConfigError
from auv_hil.model.scenario import load_scenario
from auv_hil.model.tomlcheck import data_file
from auv_hil.model.vehicle import load_vehicle


def _builtin(kind: str, name: str) -> str:
    return data_file(kind, name).read_text()


def _sub(old: str, new: str):
    return lambda s: s.replace(old, new)


@pytest.mark.parametrize("edit, needle", [
    (_sub('Ix  = { value = 5.8,', 'Ix  = { value = -5.8,'), "rigid_body.Ix.value"),
    (_sub("value = 197.95918367346938", 'value = "heavy"'), "rigid_body.m.value"),
    (_sub('value = -230.0, unit = "kg", source = "Uchihori 2021 App. B" }\nZwdot',
          'value = nan, unit = "kg", source = "x" }\nZwdot'), "added_mass.Yvdot.value"),
    (_sub('Xuu = { value = -12.7, unit = "kg/m"', 'Xuu = { value = -12.7, unit = "N"'),
     "damping.Xuu.unit"),
    (_sub("[damping]\n", '[damping]\nXvv = { value = 1.0, unit = "kg/m", source = "?" }\n'),
     "damping.Xvv"),
    (lambda s: "\n".join(ln for ln in s.splitlines() if not ln.startswith("Nrr")), "damping.Nrr"),
    (_sub("value = -6.0, unit", "value = 6.0, unit"), "added_mass.Xudot"),
    (lambda s: s.replace("Yrdot = { value = 28.3", "Yrdot = { value = 900.0")
              .replace("Nvdot = { value = 28.3", "Nvdot = { value = 900.0"),
     "not positive definite"),
    (_sub("[rigid_body]", "[rigid_body"), "not valid TOML"),
])
def test_bad_vehicle_files(tmp_path, edit, needle):
    path = tmp_path / "bad.toml"
    text = _builtin("vehicles", "naminow-d")
    assert edit(text) != text, "the edit must change the file"
    path.write_text(edit(text))
    with pytest.raises(ConfigError) as exc:
        load_vehicle(path)
    assert needle in str(exc.value)
    assert str(path) in str(exc.value)


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s.replace("Ts = 0.1 ", "Ts = 0.015 "), "whole number of physics steps"),
    (lambda s: s.replace("duration_s = 30.0", "duration_s = -1.0"), "duration_s"),
    (lambda s: s.replace('kind = "paper"', 'kind = "tidal"'), "current.kind"),
    (lambda s: s.replace("V_c = 0.2 ", "V_c = true "), "current.V_c"),
    (lambda s: s.replace("t = 7.5 ", "t = 0.0 "), "strictly increasing"),
    (lambda s: s.replace("sigma = [1e-4, 1e-4, ", "sigma = ["), "ins.sigma"),
    (lambda s: s.replace("seed = 1", "seed = 1\ncolour = \"red\""), "unknown key 'colour'"),
    (lambda s: s.replace("eta = [0.5, 0.5, 0.0, 0.0, 0.0, -0.1]", "eta = [0.5, 0.5]"),
     "reference[1].eta"),
])
def test_bad_scenario_files(tmp_path, edit, needle):
    path = tmp_path / "bad.toml"
    text = _builtin("scenarios", "max-current")
    bad = edit(text)
    assert bad != text, "the edit must change the file"
    path.write_text(bad)
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    assert needle in str(exc.value)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario(tmp_path / "nope")
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "auv_hil.cli", *args], capture_output=True,
                          text=True, timeout=120)


BAD_INPUT = [
    (["simulate", "--wrench", "1,2,3", "--out", "x.csv"], "--wrench"),
    (["simulate", "--wrench", "1,2,3,4,5,nan", "--out", "x.csv"], "finite"),
    (["simulate", "--duration", "-3", "--out", "x.csv"], "--duration"),
    (["simulate", "--scenario", "atlantis", "--out", "x.csv"], "unknown scenario 'atlantis'"),
    (["simulate", "--vehicle", "nautilus", "--out", "x.csv"], "unknown vehicle 'nautilus'"),
    (["compare", "--scenario", "no-current", "--controllers", "mpc9"], "unknown controller"),
    (["simulate"], "--out"),
    (["plant", "--scenario", "no-current", "--listen", "udp://127.0.0.1:1", "--latency-ms",
      "inf"], "--latency-ms"),
    (["plant", "--scenario", "no-current", "--listen", "udp://127.0.0.1:1", "--loss", "1.5"],
     "--loss"),
    (["bridge", "--controller", "mpc1", "--scenario", "no-current", "--connect",
      "udp://127.0.0.1:1", "--cpu", "4096"], "may only use CPUs"),
    (["plant", "--scenario", "no-current", "--listen", "udp://127.0.0.1:1", "--cpu", "a"],
     "--cpu must be"),
]


def test_cli_bad_input_is_one_line_exit_2():
    """Each bad command line, run as a user runs it (a fresh interpreter), exits 2 with one
    line on stderr naming the problem. All at once: the time is each interpreter's start-up."""
    procs = [(args, needle, subprocess.Popen([sys.executable, "-m", "auv_hil.cli", *args],
                                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                             text=True))
             for args, needle in BAD_INPUT]
    for args, needle, p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, (args, err)
        assert needle in lines[0], (args, lines[0])


def test_simulate_writes_true_state(tmp_path):
    out = tmp_path / "traj.csv"
    r = _cli("simulate", "--vehicle", "naminow-d", "--scenario", "no-current",
             "--wrench", "100,0,59,0,0,0", "--duration", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "t,x,y,z,phi,theta,psi,u,v,w,p,q,r"
    assert len(lines) == 1 + 201
    last = [float(v) for v in lines[-1].split(",")]
    assert last[0] == pytest.approx(2.0)
    assert last[7] > 0.5 and abs(last[9]) < 1e-6  # surging, heave balanced by Z = 59 N


def test_every_subcommand_has_help(capsys):
    """``auv-hil NAME --help`` prints its usage and exits 0, for every subcommand (in-process:
    the bad-input test above runs the CLI in fresh interpreters)."""
    from auv_hil.cli import build_parser, main
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        out = capsys.readouterr().out
        assert done.value.code == 0 and "usage:" in out, name
