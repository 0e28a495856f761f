"""Under a flood: a real-time plant and bridge keep docking while garbage pours into both, with
signing on (the screen refuses before the signature is checked, so this covers the unsigned
path's refusals too; the full 20 000 datagrams/s runs over the whole scenario, unsigned and
signed: ``make bench``)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from auv_hil.model.tomlcheck import data_file

pytestmark = pytest.mark.slow
RATE = 5000.0


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    """max-current, 15 s with the step at 2.5 s: the docking transient and a 5 s final window."""
    text = data_file("scenarios", "max-current").read_text()
    text = text.replace("duration_s = 30.0", "duration_s = 15.0").replace(
        "t = 7.5 ", "t = 2.5 ")
    path = tmp_path_factory.mktemp("flood") / "short.toml"
    path.write_text(text)
    return str(path)


def _assert_docks_undisturbed(r: dict) -> None:
    fe, ps, bs = r["final_error"], r["services"]["plant"], r["services"]["bridge"]
    assert max(fe["x_mm"], fe["y_mm"], fe["z_mm"]) < 5.0, fe
    assert r["failsafe_events"] == 0 and r["state_timeouts"] == 0
    assert r["real_time_factor"] >= 0.99
    # the flood reached both services and was refused there, by kind
    assert r["relay"]["flood_rate_each"] >= 0.9 * RATE
    assert ps["frames_malformed"] > 0.5 * RATE * 10 and ps["cmds_wrong_target"] > 1000
    assert bs["frames_malformed"] > 0.5 * RATE * 10 and bs["frames_wrong_source"] > 1000
    assert sum(ps["frames_malformed_by_kind"].values()) == ps["frames_malformed"]
    # every command of the run was taken (but one in flight as the plant ends), and latency
    # statistics are of accepted ones only
    assert bs["cmds_sent"] - 1 <= ps["cmds_accepted"] <= bs["cmds_sent"]
    assert 0.0 <= ps["rx_latency_ms"]["median"] < 50.0


def test_flooded_signed_loop_still_docks(short_scenario, tmp_path, capsys):
    """Through ``auv-hil flood``: what it prints is its JSON's outcome."""
    from auv_hil.cli import main
    from auv_hil.cli.services import flood_line
    key = tmp_path / "k.key"
    key.write_text(os.urandom(32).hex())
    key.chmod(stat.S_IRUSR | stat.S_IWUSR)
    rep = tmp_path / "flood.json"
    assert main(["flood", "--scenario", short_scenario, "--rate", str(RATE), "--seed", "0",
                 "--signing-key", str(key), "--json", str(rep)]) == 0
    r = json.loads(rep.read_text())
    _assert_docks_undisturbed(r)
    assert r["signed"]
    assert capsys.readouterr().out == flood_line(r) + "\n"
