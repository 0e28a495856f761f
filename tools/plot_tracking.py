"""Top view of a tracking run (docs/tracking.png): the dock's path and each controller's, from
``auv-hil compare --record PREFIX`` files.

    auv-hil compare --scenario docs/circling-dock.toml --controllers mpc1-robust,pid-dp \\
        --record /tmp/circ-
    python tools/plot_tracking.py /tmp/circ- mpc1-robust,pid-dp docs/tracking.png
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main() -> None:
    prefix, names, out = sys.argv[1], sys.argv[2].split(","), sys.argv[3]
    fig, (top, err) = plt.subplots(1, 2, figsize=(11, 5), constrained_layout=True)
    for i, name in enumerate(names):
        r = np.load(f"{prefix}{name}.npz")
        if i == 0:
            top.plot(r["ref"][:, 1], r["ref"][:, 0], "k--", lw=1.2, label="dock (target)")
        top.plot(r["x"][:, 1], r["x"][:, 0], lw=1.0, label=name)
        e = np.linalg.norm(r["x"][:, :3] - r["ref"][:, :3], axis=1) * 1e3
        err.semilogy(r["t"], np.maximum(e, 1e-3), lw=1.0, label=name)
    top.set_xlabel("east y (m)")
    top.set_ylabel("north x (m)")
    top.set_aspect("equal")
    top.set_title("top view")
    top.legend(fontsize=8)
    err.set_xlabel("t (s)")
    err.set_ylabel("position error (mm)")
    err.set_title("distance to the dock")
    err.legend(fontsize=8)
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
