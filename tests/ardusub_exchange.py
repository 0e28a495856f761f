"""The recorded JSON exchange between ArduSub's SITL firmware and our ardupilot-json plant
(``tests/data/ardusub_json_exchange.json``, recorded by ``tools/record_ardusub_json.py``), as the
thruster and JSON physics tests read it."""

from __future__ import annotations

import json
from pathlib import Path

from plant_sim.json_protocol import parse_servo

FIXTURE = Path(__file__).parent / "data" / "ardusub_json_exchange.json"
AXES_STICK = {"x": 0, "y": 0, "z": 500, "r": 0, "s": 0, "t": 0}



def exchange() -> list[dict]:
    return json.loads(FIXTURE.read_text())["exchanges"]


def labelled() -> dict[str, tuple[int, ...]]:
    """Label -> the thrusters' PWM the firmware sent for that MANUAL_CONTROL (armed, settled)."""
    return {r["label"].removeprefix("moving, "): parse_servo(bytes.fromhex(r["servo"])).pwm[:8]
            for r in exchange() if r["label"] not in ("boot", "booting", "moving")}


def stick(label: str) -> dict[str, int]:
    axes = dict(AXES_STICK)
    if label != "neutral":
        for part in label.split(","):
            k, v = part[0], part[1:]
            axes[k] = int(v)
    return axes
