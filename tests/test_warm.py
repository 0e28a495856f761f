"""The compiled-kernel cache is filled at install: where each unit's cache lives, and that the
installer runs the installed ``auv-hil warm-cache`` with the unit's NUMBA_CACHE_DIR."""

from __future__ import annotations

import stat
import sys

import pytest

from auv_hil.errors import ConfigError
from auv_hil.service.deploy import SOURCE as SRC
from auv_hil.service.deploy import UNITS, install, main, unit_cache_dir, warm_unit_caches


def test_cache_dir_of_a_unit():
    dyn = "[Service]\nDynamicUser=yes\nCacheDirectory=auv-hil-bridge\n"
    assert str(unit_cache_dir(dyn, "/c")) == "/c/private/auv-hil-bridge"
    assert str(unit_cache_dir("[Service]\nCacheDirectory=x y\n", "/c")) == "/c/x"
    assert unit_cache_dir("[Service]\nDynamicUser=yes\n") is None
    for name in UNITS:   # the shipped units say where their cache is, and NUMBA_CACHE_DIR agrees
        text = (SRC / name).read_text()
        cache = unit_cache_dir(text, "/var/cache")
        assert cache is not None and f"NUMBA_CACHE_DIR=/var/cache/{cache.name}" in text


def _fake_prefix(tmp_path, code: int = 0):
    """A prefix whose auv-hil records the NUMBA_CACHE_DIR it was run with."""
    exe = tmp_path / "prefix" / "bin" / "auv-hil"
    exe.parent.mkdir(parents=True)
    log = tmp_path / "calls"
    exe.write_text(f"#!/bin/sh\necho \"$1 $NUMBA_CACHE_DIR\" >> {log}\necho warm\nexit {code}\n")
    exe.chmod(0o755)
    return str(exe.parent.parent), log


def test_install_warms_each_units_cache(tmp_path):
    prefix, log = _fake_prefix(tmp_path)
    cache_root = tmp_path / "cache"
    assert main(["--prefix", prefix, "--config-dir", str(tmp_path / "etc"), "--unit-dir",
                 str(tmp_path / "units"), "--source", str(SRC), "--cache-root",
                 str(cache_root)]) == 0
    calls = log.read_text().split("\n")
    for name in ("auv-hil-plant", "auv-hil-bridge"):
        assert f"warm-cache {cache_root}/private/{name}" in calls
        assert stat.S_IMODE((cache_root / "private" / name).stat().st_mode) == 0o700
    assert stat.S_IMODE((cache_root / "private").stat().st_mode) == 0o700


def test_a_failed_warm_is_an_error(tmp_path):
    prefix, _ = _fake_prefix(tmp_path, code=1)
    install(prefix, str(tmp_path / "etc"), str(tmp_path / "units"), SRC)
    with pytest.raises(ConfigError, match="warming"):
        warm_unit_caches(prefix, str(tmp_path / "units"), str(tmp_path / "cache"))


def test_warm_cache_command_is_there():
    import subprocess
    r = subprocess.run([sys.executable, "-m", "auv_hil.cli", "warm-cache", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "NUMBA_CACHE_DIR" in r.stdout


_AFTER_WARM = r"""
import json, sys
from numba.core.registry import CPUDispatcher
from auv_hil.harness.warm import warm_cache
from auv_hil.controllers import PRESETS, make_controller
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.offline.closed_loop import run_closed_loop
from auv_hil.sim.predictor import Predictor


def compiled():
    return {f"{n}.{k}": sorted(map(str, v.signatures)) for n, m in list(sys.modules.items())
            if n.split(".")[0] in ("auv_hil", "plant_sim", "bridge")
            for k, v in vars(m).items() if isinstance(v, CPUDispatcher) and v.__module__ == n}


r = warm_cache()
warmed = compiled()
for scenario in ("max-current", "no-current"):
    sc = load_scenario(scenario).with_(duration_s=1.0)
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    Predictor(model)(sc.eta0, sc.nu0, sc.eta0 * 0.0 + 1.0, 0.05)
    for name in sorted(PRESETS):
        run_closed_loop(sc, model, make_controller(name, model, sc.Ts))
print(json.dumps({"report": r, "warmed": warmed, "after": compiled()}))
"""


@pytest.mark.slow
def test_warm_cache_leaves_nothing_to_compile():
    """In a fresh interpreter: after ``warm_cache`` a plant, the predictor and every controller
    preset run a control loop without one new compilation (no kernel gains a signature), on
    both built-in scenarios' vehicles and currents. Kernels only called from other kernels are
    part of their callers' machine code, so the entry points are what must be warmed."""
    import json
    import subprocess

    from auv_hil.controllers import PRESETS
    from auv_hil.harness.procs import service_env
    env = service_env()
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", _AFTER_WARM], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    assert set(r["report"]["seconds"]) == {"plant_and_predictor", *PRESETS}
    assert r["report"]["cache_dir"] == "(next to the sources)"
    assert any(r["warmed"].values())            # the kernels were found at all
    grew = {k: (r["warmed"][k], v) for k, v in r["after"].items() if v != r["warmed"].get(k)}
    assert not grew, grew
