"""Injected faults on the networked loop: the plant killed and restarted under a running bridge."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from auv_hil.harness.procs import free_port, service_env


@pytest.mark.slow
def test_plant_restart_resets_the_controller_and_docks_again(tmp_path, services):
    url = f"udp://127.0.0.1:{free_port()}"
    plant_args = ("plant", "--scenario", "max-current", "--clock", "realtime", "--listen", url)
    bstats, ready = tmp_path / "bridge.json", tmp_path / "p1.ready"
    p1 = services.spawn("plant1", *plant_args, "--ready-file", str(ready))
    bridge = services.spawn("bridge", "bridge", "--controller", "mpc1-robust", "--connect", url,
                            "--scenario", "max-current", "--clock", "realtime", "--stats-json",
                            str(bstats))
    services.wait_ready_file(ready, p1)          # the clock runs: the bridge commands ...
    services.wait_until(lambda: bridge.counter("cmds sent") >= 30,
                        "the bridge to send 30 commands (3 s of control)")
    p1.signal(signal.SIGKILL)   # ... and the vehicle side dies mid-run ...
    p1.wait(20)
    time.sleep(1.0)   # the scenario: no vehicle for 1 s (> the bridge's 0.5 s state timeout)
    # ... and comes back from t = 0. 20 s are enough to dock again: offline, MPC1 is within 5 mm
    # of the reference from t = 15.6 s on, and the check is over the last 5 s (50 frames)
    p2 = services.spawn("plant2", *plant_args, "--duration", "20", "--stats-json",
                        str(tmp_path / "p2.json"), "--record", str(tmp_path / "p2.npz"))
    assert p2.wait(90) == 0, p2.describe()
    bridge.stop()
    b = json.loads(bstats.read_text())
    assert b["plant_resets"] >= 1 and b["state_timeouts"] >= 1
    s2 = json.loads((tmp_path / "p2.json").read_text())
    assert s2["failsafe_events"] == 0 and s2["cmds_rejected_invalid"] == 0
    rec = np.load(tmp_path / "p2.npz")
    assert int(rec["frames"]) == 200
    final = np.abs(rec["x"][-50:, :3] - rec["ref"][-50:, :3]).mean(axis=0)
    assert final.max() < 0.02   # the restarted vehicle docked under the reset controller


@pytest.mark.slow
def test_link_loss_qp_failure_and_slow_steps_each_get_their_reaction(tmp_path, services):
    """One real-time run, four faults, each with its documented reaction:
    command link down -> plant failsafe within command_timeout, left when commands return;
    QPs failing -> the hold fallback, flagged on the wire and counted;
    steps slower than Ts -> deadline misses counted;
    state link down -> the bridge stops commanding (state timeout), the plant fails safe.
    The faults are 3 s apart (each over in 1.5 s at most, the reaction within 0.5 s after it) and
    the run ends 3 s after the last one: 15 s of vehicle time instead of the scenario's 30."""
    url = f"udp://127.0.0.1:{free_port()}"
    ps, bs = tmp_path / "plant.json", tmp_path / "bridge.json"
    plant = services.spawn("plant", "plant", "--scenario", "max-current", "--clock", "realtime",
                           "--listen", url, "--stats-json", str(ps), "--outage", "12,1",
                           "--duration", "15")
    bridge = services.spawn("bridge", "bridge", "--controller", "mpc1-robust", "--connect", url,
                            "--scenario", "max-current", "--clock", "realtime", "--stats-json",
                            str(bs), "--outage", "3,1.5", "--inject-qp-failure", "6,1",
                            "--inject-slow-step", "9,1,150")
    assert plant.wait(90 + 15) == 0, plant.describe()
    bridge.stop()
    p, b = json.loads(ps.read_text()), json.loads(bs.read_text())
    assert p["failsafe_events"] >= 2                      # one per link outage
    for fs in p["failsafe_periods"]:
        assert fs["enter_s"] - fs["last_cmd_s"] <= 0.5 + 0.01 + 0.02
        assert fs["exit_s"] is not None                   # and control came back each time
    assert b["fallbacks"] >= 8 and b["qp_failures"] >= 8  # ~10 periods of injected failure
    assert p["cmds_flagged_fallback"] >= 8                # the flag crossed the wire
    assert b["deadline_misses"] >= 5                      # ~7 slow steps of 150 ms > Ts
    assert b["state_timeouts"] >= 1
    assert p["cmds_rejected_invalid"] == 0


_NO_LATE_COMPILE = r"""
import json, sys
import numpy as np
import numba
from auv_hil.controllers import compiled
from auv_hil.model import compiled as fastplant
from auv_hil.harness.procs import free_port
from bridge.service import BridgeConfig, BridgeService

def signatures():
    return {f"{mod.__name__}.{n}": len(f.signatures) for mod in (compiled, fastplant)
            for n, f in vars(mod).items() if isinstance(f, numba.core.registry.CPUDispatcher)}

out = {}
for ctrl in sys.argv[1:]:
    b = BridgeService(BridgeConfig(controller=ctrl, connect=f"udp://127.0.0.1:{free_port()}",
                                   scenario="max-current", clock="realtime"))
    before = signatures()
    rng = np.random.default_rng(0)
    for i in range(40):
        eta = rng.normal(0, [1, 1, 0.5, 0.05, 0.05, 0.5])
        nu = rng.normal(0, [0.2, 0.2, 0.1, 0.02, 0.02, 0.05])
        b.ctrl.step(0.1 * i, eta, nu, np.zeros(6), tau_applied=rng.normal(0, 100, 6))
        b.predict(eta, nu, b.ctrl.tau_prev, 0.03)
    after = signatures()
    out[ctrl] = {k: (before[k], after[k]) for k in after if after[k] != before[k]}
    b.ep.close()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_the_bridge_compiles_everything_before_it_says_ready():
    """A kernel first compiled in the middle of a real-time run stalls the loop for seconds (on a
    cold numba cache: past the systemd watchdog). After the bridge's warm-up no controller step
    may need a new compiled signature."""
    import sys
    r = subprocess.run([sys.executable, "-c", _NO_LATE_COMPILE, "mpc1", "mpc1-robust", "mpc2",
                        "mpc3"], env=service_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    late = json.loads(r.stdout.strip().splitlines()[-1])
    assert late == {"mpc1": {}, "mpc1-robust": {}, "mpc2": {}, "mpc3": {}}
