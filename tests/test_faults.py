"""Injected faults on the networked loop: the plant killed and restarted under a running bridge."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np

from auv_hil.sitl import _cmd, free_port, service_env


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(_cmd(*args), env=service_env(), stderr=subprocess.DEVNULL)


def test_plant_restart_resets_the_controller_and_docks_again(tmp_path):
    url = f"udp://127.0.0.1:{free_port()}"
    plant_args = ("plant", "--scenario", "max-current", "--clock", "realtime", "--listen", url)
    bstats = tmp_path / "bridge.json"
    p1 = _spawn(*plant_args)
    bridge = _spawn("bridge", "--controller", "mpc1-robust", "--connect", url, "--scenario",
                    "max-current", "--clock", "realtime", "--stats-json", str(bstats))
    time.sleep(8.0)
    p1.send_signal(signal.SIGKILL)   # the vehicle side dies mid-run ...
    p1.wait()
    time.sleep(1.0)
    p2 = _spawn(*plant_args, "--stats-json", str(tmp_path / "p2.json"), "--record",
                str(tmp_path / "p2.npz"))   # ... and comes back from t = 0
    try:
        assert p2.wait(timeout=90) == 0
    finally:
        bridge.send_signal(signal.SIGTERM)
        bridge.wait(timeout=20)
    b = json.loads(bstats.read_text())
    assert b["plant_resets"] >= 1 and b["state_timeouts"] >= 1
    s2 = json.loads((tmp_path / "p2.json").read_text())
    assert s2["failsafe_events"] == 0 and s2["cmds_rejected_invalid"] == 0
    rec = np.load(tmp_path / "p2.npz")
    final = np.abs(rec["x"][-50:, :3] - rec["ref"][-50:, :3]).mean(axis=0)
    assert final.max() < 0.02   # the restarted vehicle docked under the reset controller
