"""``make bench``: the ArduSub SITL firmware loop's speed with its built-in physics and with
ours as its JSON physics, in turn (``auv_hil/harness/ardusub_speed.py``), results in
bench/ardusub-speed.json. Needs the firmware: ``AUV_HIL_ARDUSUB_SITL`` (skipped without)."""

from __future__ import annotations

import json
import sys

import auv_hil  # noqa: F401  (pins BLAS threads)
from auv_hil.harness.ardusub_firmware import firmware_path
from auv_hil.harness.ardusub_speed import compare_speeds


def main(argv: list[str]) -> int:
    fw = firmware_path(argv[0] if argv else None)
    if fw is None:
        print("ardusub speed: skipped (set AUV_HIL_ARDUSUB_SITL to the firmware)")
        return 0
    r = compare_speeds(fw, rounds=3)
    with open("bench/ardusub-speed.json", "w") as fh:
        json.dump(r, fh, indent=2)
    print("| round | built-in physics x | our JSON physics x | ratio | CPU us/frame: built-in, "
          "firmware (JSON), ours |\n|---|---|---|---|---|")
    for i, row in enumerate(r["rounds"], 1):
        c = row["cpu_us_per_frame"]
        print(f"| {i} | {row['builtin']:.1f} | {row['json']:.1f} | {row['ratio']:.2f} | "
              f"{c['builtin']:.1f}, {c['json_firmware']:.1f}, {c['json_physics']:.1f} |")
    print(f"load average {r['loadavg'][0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
