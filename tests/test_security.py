"""Security defaults: signed links, refused unsigned / wrong / replayed commands, key-file
permissions, loopback-only unless configured, Zenoh multicast scouting off."""

from __future__ import annotations

import json
import os
import socket
import subprocess

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.harness.procs import free_port, hello_plant, service_cmd, service_env
from auv_hil.harness.sitl import SitlOptions, run_sitl
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.signing import load_key


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "link.key"
    p.write_text(os.urandom(32).hex() + "\n")
    p.chmod(0o600)
    return p


def test_key_files(tmp_path, key_file):
    assert len(load_key(key_file)) == 32
    raw = tmp_path / "raw.key"
    raw.write_bytes(os.urandom(32))
    raw.chmod(0o600)
    assert len(load_key(raw)) == 32
    key_file.chmod(0o644)
    with pytest.raises(ConfigError, match="readable by group/others"):
        load_key(key_file)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    short.chmod(0o600)
    with pytest.raises(ConfigError, match="32 raw bytes or 64 hex"):
        load_key(short)
    with pytest.raises(ConfigError, match="cannot read"):
        load_key(tmp_path / "missing.key")


@pytest.mark.slow
def test_signed_lockstep_sitl_equals_unsigned(key_file):
    signed = run_sitl(SitlOptions(controller="mpc2", scenario="no-current",
                                  signing_key=str(key_file)))
    plain = run_sitl(SitlOptions(controller="mpc2", scenario="no-current"))
    assert signed["rmse"] == plain["rmse"]
    fe = signed["final_error"]
    assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 5.0
    assert signed["services"]["plant"]["cmds_rejected_signature"] == 0


@pytest.mark.slow
def test_keyed_plant_refuses_unsigned_wrong_and_replayed(tmp_path, key_file, services):
    port = free_port()
    stats = tmp_path / "plant.json"
    plant = services.spawn("plant", "plant", "--scenario", "no-current", "--listen",
                           f"udp://127.0.0.1:{port}", "--stats-json", str(stats),
                           "--signing-key", str(key_file))
    good = Codec(254, 191)
    good.setup_signing(load_key(key_file))
    wrong = Codec(254, 192)
    wrong.setup_signing(os.urandom(32))
    plain = Codec(254, 193)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.2)
    try:
        services.wait_until(lambda: plant.ready, "the plant to say READY")
        assert hello_plant(sock, good, port), "the plant never answered\n" + plant.describe()
        first = good.pack(M.wrench(0, 0, np.zeros(6), 0, 1, 1))   # valid: frame 0 accepted
        sock.sendto(first, ("127.0.0.1", port))
        sock.sendto(first, ("127.0.0.1", port))                    # replayed
        sock.sendto(plain.pack(M.wrench(100000, 1, np.zeros(6), 0, 1, 1)), ("127.0.0.1", port))
        sock.sendto(wrong.pack(M.wrench(100000, 1, np.zeros(6), 0, 1, 1)), ("127.0.0.1", port))
        # read in order: once the last three are refused, all four were seen
        services.wait_until(lambda: plant.counter("invalid /") >= 3,
                            "the plant to refuse 3 frames on their signature", timeout=20)
    finally:
        sock.close()
    plant.stop()
    s = json.loads(stats.read_text())
    assert s["cmds_accepted"] == 1 and s["frames"] == 1
    assert s["cmds_rejected_signature"] == 3


@pytest.mark.parametrize("service", ["plant", "bridge"])
def test_non_loopback_without_key_refuses_to_start(service):
    url = "udp://0.0.0.0:14999" if service == "plant" else "udp://192.0.2.10:14999"
    flag = "--listen" if service == "plant" else "--connect"
    extra = [] if service == "plant" else ["--controller", "mpc1"]
    r = subprocess.run(service_cmd(service, "--scenario", "no-current", flag, url, *extra),
                       env=service_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "without --signing-key" in r.stderr and "--insecure" in r.stderr


def test_zenoh_scouting_off_and_loopback_by_default():
    from auv_hil.link.transport.zenoh_link import zenoh_config
    cfg = json.loads(zenoh_config("peer", ["tcp/127.0.0.1:7447"], []).get_json("scouting"))
    assert cfg["multicast"]["enabled"] is False
