"""Records that survive a crash (issue 18, item 6): ``--record`` is streamed, and a plant killed
with SIGKILL leaves a file that :func:`auv_hil.link.records.load_record` reads."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.harness.procs import free_port, service_cmd, service_env
from auv_hil.link.records import REC_MAGIC, RecordStream, load_record, save_npz_atomic


def test_a_stream_reads_back_row_by_row_and_drops_a_cut_row(tmp_path):
    path = tmp_path / "r.rec"
    rec = RecordStream(str(path), {"t": 1, "x": 3}, {"Ts": 0.1})
    for k in range(5):
        rec.append(k * 0.1, np.arange(3) + k)
    rec.fh.flush()
    with open(path, "ab") as fh:   # what a kill in the middle of a write leaves
        fh.write(np.zeros(2).tobytes())
    r = load_record(path)
    assert int(r["frames"]) == 5 and r["meta"] == {"Ts": 0.1}
    assert np.allclose(r["t"], np.arange(5) * 0.1)
    assert np.array_equal(r["x"][4], [4.0, 5.0, 6.0])
    with pytest.raises(ValueError, match="the columns take 4"):
        rec.append(0.0, np.zeros(2), 1.0, 2.0)


def test_the_finished_npz_and_a_stranger_file(tmp_path):
    save_npz_atomic(str(tmp_path / "a.npz"), t=np.arange(3.0), x=np.ones((3, 2)))
    r = load_record(tmp_path / "a.npz")
    assert set(r) == {"t", "x"} and r["x"].shape == (3, 2)
    assert not list(tmp_path.glob("*.tmp*"))
    (tmp_path / "b").write_text("hello")
    with pytest.raises(ConfigError, match="neither"):
        load_record(tmp_path / "b")


def _rows_on_disk(path) -> int:
    """Full rows (t, x, ref, tau: 25 floats) the plant's stream holds now."""
    try:
        with open(path, "rb") as fh:
            if fh.read(len(REC_MAGIC)) != REC_MAGIC:
                return 0
            fh.readline()
            offset = fh.tell()
        return (os.path.getsize(path) - offset) // (25 * 8)
    except FileNotFoundError:
        return 0


@pytest.mark.slow
def test_a_plant_killed_mid_run_leaves_a_record_that_loads(tmp_path):
    """A real-time plant with no controller (its clock starts at once, the failsafe wrench
    holds): killed once its record holds 30 rows (3 s of the scenario's 0.1 s instants), the file
    loads with every row written before the kill, in order and finite."""
    rec = tmp_path / "rec.npz"
    p = subprocess.Popen(service_cmd(
        "plant", "--scenario", "max-current", "--clock", "realtime", "--no-wait",
        "--listen", f"udp://127.0.0.1:{free_port()}", "--record", str(rec)),
        env=service_env(), stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while _rows_on_disk(rec) < 30:
            assert p.poll() is None, "the plant ended early"
            assert time.monotonic() < deadline, "the record never reached 30 rows"
            time.sleep(0.1)
        seen = _rows_on_disk(rec)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    assert p.returncode == -signal.SIGKILL
    r = load_record(rec)
    n = int(r["frames"])
    assert n >= seen >= 30
    assert np.allclose(np.diff(r["t"]), 0.1)              # one row per control instant
    assert r["t"][0] == 0.0 and np.isfinite(r["x"]).all() and np.isfinite(r["tau"]).all()
    assert r["meta"]["Ts"] == 0.1
    # the vehicle moved under the current: the rows are the trajectory, not one state copied
    assert np.abs(r["x"][-1, :3] - r["x"][0, :3]).max() > 0.0
