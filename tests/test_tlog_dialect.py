"""Readable logs (issue 18, item 7): a tlog opens with our dialect in pymavlink's own tools, by
the documented setting (auv_hil.link.wire.pymavlink_dialect), and shows AUV_WRENCH by name."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from auv_hil.link.records import Tlog
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as msg
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.pymavlink_dialect import NAME, install


def _tlog(path) -> None:
    """What the bridge's tlog holds: its heartbeat and wrenches (3 of them)."""
    log, codec = Tlog(str(path)), Codec(1, 191)
    log.write(codec.pack(msg.heartbeat(d.MAV_TYPE_ONBOARD_CONTROLLER)))
    for k in range(3):
        log.write(codec.pack(msg.wrench(k * 100_000, k, np.full(6, k + 0.5), 0, 1, 1)))
    log.close()


def test_mavlogdump_shows_the_wrench_by_name(tmp_path):
    tlog = tmp_path / "bridge.tlog"
    _tlog(tlog)
    assert install().name == f"{NAME}.py"
    assert install().exists()            # a second install is a no-op
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--dialect", NAME,
                          str(tlog)], capture_output=True, text=True, timeout=120, check=True)
    lines = [ln for ln in out.stdout.splitlines() if "AUV_WRENCH" in ln]
    assert len(lines) == 3 and "fx : 2.5" in lines[2] and "UNKNOWN_50000" not in out.stdout


def test_mavutil_takes_the_dialect_from_the_environment(tmp_path):
    tlog = tmp_path / "bridge.tlog"
    _tlog(tlog)
    install()
    code = ("from pymavlink import mavutil\n"
            f"m = mavutil.mavlink_connection({str(tlog)!r})\n"
            "print([x.get_type() for x in iter(m.recv_match, None)])")
    env = {**os.environ, "MAVLINK20": "1", "MAVLINK_DIALECT": NAME}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == str(["HEARTBEAT"] + ["AUV_WRENCH"] * 3)
