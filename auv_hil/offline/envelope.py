"""The docking envelope (``auv-hil campaign --envelope N``): a seeded quasi-random sample of
targets and currents, the per-controller table of how the runs ended, and the divergence map.

Each sample point is a docking target, reached from rest at the origin by the scenario's
reference step (its last reference entry is replaced), under the paper's current model with
the sampled parameters (``BOUNDS``):

* target x, y in [-10, 10] m, z in [-2, 2] m (NED), yaw psi anywhere in [-pi, pi] rad, roll
  and pitch 0; the vehicle's initial heading anywhere in [-pi, pi] too (so many turns cross
  +-pi), held until the step;
* current V_c in [0, 0.8] m/s, beta_c in [0, pi/4] rad/s, offset d_c in [0, 0.2] m/s.

A run lasts as long as its approach needs (:func:`run_length`): the step, the planned approach
at ``mpc1-robust``'s limits, and ``SETTLE_S`` to settle and be judged.

The sample is a scrambled Sobol' sequence (default) or a Latin hypercube, from
``scipy.stats.qmc``, seeded: the same n and seed give the same points on every machine. The
same points run on every scenario (INS level) and controller, so the table compares them on
equal terms.

A run *docks* when it did not diverge, never tilted its hull past ``DOCK_TILT_RAD`` in roll or
pitch, and ends within ``DOCK_POS_MM`` of the target position (each axis) and ``DOCK_ATT_MRAD``
of the target attitude (each angle), as mean |error| over the last 5 s.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from auv_hil.errors import ConfigError

BOUNDS: dict[str, tuple[float, float]] = {
    "ref_x": (-10.0, 10.0),          # m
    "ref_y": (-10.0, 10.0),          # m
    "ref_z": (-2.0, 2.0),            # m
    "ref_psi": (-math.pi, math.pi),  # rad
    "init_psi": (-math.pi, math.pi),  # rad, the vehicle's heading at the start
    "V_c": (0.0, 0.8),               # m/s
    "beta_c": (0.0, math.pi / 4),    # rad/s
    "d_c": (0.0, 0.2),               # m/s
}
BOUNDS_DOC = {"bounds": {k: list(v) for k, v in BOUNDS.items()},
              "units": {"ref_x": "m", "ref_y": "m", "ref_z": "m", "ref_psi": "rad",
                        "init_psi": "rad", "V_c": "m/s", "beta_c": "rad/s", "d_c": "m/s"}}
SAMPLERS = ("sobol", "lhs")
STEP_S = 7.5
"""When the step comes (s): the paper's scenarios' last reference time."""
SETTLE_S = 25.0
"""Time after the planned approach ends to settle and be judged (the last 5 s of it)."""


def run_length(point: dict[str, float]) -> float:
    """The run length (s) of an envelope point: the step, the planned approach from rest at
    the origin (heading ``init_psi``) to the target at ``mpc1-robust``'s limits
    (``controllers.approach.planned_duration``), and ``SETTLE_S``."""
    from auv_hil.controllers.approach import planned_duration

    start = np.array([0, 0, 0, 0, 0, point.get("init_psi", 0.0)])
    goal = np.array([point.get("ref_x", 0.0), point.get("ref_y", 0.0), point.get("ref_z", 0.0),
                     0, 0, point.get("ref_psi", 0.0)])
    return STEP_S + planned_duration(start, goal) + SETTLE_S
DOCK_POS_MM = 5.0
DOCK_ATT_MRAD = 5.0
DOCK_TILT_RAD = 0.5
OUTCOMES = ("docked", "not docked", "roll-over", "broached", "runaway", "numerical")


def sample(n: int, seed: int = 0, sampler: str = "sobol") -> list[dict[str, float]]:
    """n points of the envelope, seeded. A Sobol' sample of n not a power of two is the first n
    points of the scrambled sequence (scipy warns that its balance is then not exact)."""
    from scipy.stats import qmc

    if n < 1:
        raise ConfigError(f"--envelope must be >= 1, got {n}")
    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler {sampler!r}: choose from {', '.join(SAMPLERS)}")
    d = len(BOUNDS)
    if sampler == "sobol":
        eng = qmc.Sobol(d=d, scramble=True, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            u = eng.random(n)
    else:
        u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    lo, hi = zip(*BOUNDS.values(), strict=True)
    pts = qmc.scale(u, lo, hi)
    return [{k: float(v) for k, v in zip(BOUNDS, row, strict=True)} for row in pts]


def final_pos_mm(r: dict) -> float | None:
    """Worst axis of the final position error (mm), None for a run that could not start."""
    fe = r.get("final_error")
    return None if fe is None else max(fe["x_mm"], fe["y_mm"], fe["z_mm"])


def final_att_mrad(r: dict) -> float | None:
    """Worst angle of the final attitude error (mrad, wrapped)."""
    fe = r.get("final_error")
    return None if fe is None else max(fe["phi_mrad"], fe["theta_mrad"], fe["psi_mrad"])


def outcome(r: dict) -> str:
    """One of ``OUTCOMES`` for a run of the campaign."""
    if r["diverged"]:
        return r["divergence_reason"] or "numerical"
    pa = r["peak_attitude"]
    ok = (final_pos_mm(r) < DOCK_POS_MM and final_att_mrad(r) < DOCK_ATT_MRAD
          and pa["roll_rad"] <= DOCK_TILT_RAD and pa["pitch_rad"] <= DOCK_TILT_RAD)
    return "docked" if ok else "not docked"


def _stats(vals: list[float | None]) -> dict[str, float | None]:
    """median, p95 and max; a None (never reached) counts as +inf, and a statistic that is
    +inf is reported as None."""
    if not vals:
        return {"median": None, "p95": None, "max": None}
    a = np.array([math.inf if v is None else v for v in vals], float)

    def fin(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None
    return {"median": fin(np.percentile(a, 50, method="lower") if np.isinf(a).any()
                          else np.median(a)),
            "p95": fin(np.percentile(a, 95, method="higher") if np.isinf(a).any()
                       else np.percentile(a, 95)),
            "max": fin(a.max())}


def summarise(runs: list[dict]) -> list[dict]:
    """Per scenario and controller: runs, divergence rate and reasons, outcomes, final
    position (mm) and attitude (mrad) error, peak roll and pitch (rad) and the time (s) to
    within 5 cm and 5 mrad of the target (None: not there at the end), as median, p95, max."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in runs:
        groups.setdefault((r["scenario"], r["controller"]), []).append(r)
    out = []
    for (sc, ctrl), rs in groups.items():
        ok = [r for r in rs if r["final_error"] is not None]
        outs = [outcome(r) for r in rs]
        out.append({
            "scenario": sc, "controller": ctrl, "n": len(rs),
            "divergence_rate": sum(r["diverged"] for r in rs) / len(rs),
            "outcomes": {o: outs.count(o) for o in OUTCOMES},
            "final_pos_mm": _stats([final_pos_mm(r) for r in ok]),
            "final_att_mrad": _stats([final_att_mrad(r) for r in ok]),
            "peak_roll_rad": _stats([r["peak_attitude"]["roll_rad"] for r in ok]),
            "peak_pitch_rad": _stats([r["peak_attitude"]["pitch_rad"] for r in ok]),
            "settle_s": _stats([r["settle_s"] for r in ok]),
            "not_settled": sum(r["settle_s"] is None for r in rs),
            "qp_failures": sum(r["qp_failures"] or 0 for r in rs)})
    return out


def _f(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _trio(s: dict, fmt: str) -> str:
    return " / ".join(_f(s[k], fmt) for k in ("median", "p95", "max"))


def table(summary: list[dict]) -> str:
    """The envelope table (markdown): one row per scenario and controller."""
    lines = ["| scenario | controller | runs | diverged (roll-over / broached / runaway / "
             "numerical) | "
             "docked | final pos. mm | final att. mrad | peak roll rad | peak pitch rad | "
             "to 5 cm & 5 mrad, s (not there) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        o = s["outcomes"]
        lines.append(
            f"| {s['scenario']} | {s['controller']} | {s['n']} | "
            f"{100 * s['divergence_rate']:.1f} % ({o['roll-over']} / {o['broached']} / "
            f"{o['runaway']} / "
            f"{o['numerical']}) | {o['docked']} | {_trio(s['final_pos_mm'], '.2f')} | "
            f"{_trio(s['final_att_mrad'], '.2f')} | {_trio(s['peak_roll_rad'], '.3f')} | "
            f"{_trio(s['peak_pitch_rad'], '.3f')} | {_trio(s['settle_s'], '.1f')} "
            f"({s['not_settled']}) |")
    lines += ["", "Each cell median / p95 / max over the runs; '-' where a statistic is not "
              "reached (runs that never got within 5 cm and 5 mrad count as never). Docked: "
              f"not diverged, |roll|, |pitch| <= {DOCK_TILT_RAD} rad throughout, final error "
              f"< {DOCK_POS_MM:g} mm and < {DOCK_ATT_MRAD:g} mrad per axis."]
    return "\n".join(lines)


_COLOURS = {"docked": "tab:green", "not docked": "tab:orange", "roll-over": "tab:red",
            "broached": "tab:cyan", "runaway": "tab:purple", "numerical": "black"}


def divergence_map(report: dict, path: str) -> None:
    """One panel per scenario (row) and controller (column): the targets' x-y, coloured by
    how the run ended, marker size by target depth |z|."""
    from auv_hil.offline.figures import pyplot, save
    plt = pyplot()

    scs, ctrls = report["scenarios"], report["controllers"]
    fig, axes = plt.subplots(len(scs), len(ctrls), figsize=(3.6 * len(ctrls), 4.1 * len(scs) + 0.6),
                             squeeze=False, sharex=True, sharey=True, layout="constrained")
    for i, sc in enumerate(scs):
        for j, ctrl in enumerate(ctrls):
            ax = axes[i][j]
            rs = [r for r in report["runs"] if r["scenario"] == sc and r["controller"] == ctrl]
            outs = [outcome(r) for r in rs]
            for o in OUTCOMES:
                sel = [r for r, oo in zip(rs, outs, strict=True) if oo == o]
                if sel:
                    ax.scatter([r["params"]["ref_y"] for r in sel],
                               [r["params"]["ref_x"] for r in sel],
                               s=[8 + 20 * abs(r["params"]["ref_z"]) for r in sel],
                               c=_COLOURS[o], alpha=0.8, edgecolors="none")
            counts = ", ".join(f"{o} {outs.count(o)}" for o in OUTCOMES if outs.count(o))
            ax.set_title(f"{ctrl} @ {sc}\n{counts}", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlim(*np.array(BOUNDS["ref_y"]) * 1.1)
            ax.set_ylim(*np.array(BOUNDS["ref_x"]) * 1.1)
            ax.plot(0, 0, "k+", markersize=8)
            if i == len(scs) - 1:
                ax.set_xlabel("target y (east) / m")
            if j == 0:
                ax.set_ylabel("target x (north) / m")
    handles = [plt.Line2D([], [], marker="o", linestyle="", color=_COLOURS[o], label=o)
               for o in OUTCOMES]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(OUTCOMES), fontsize=8,
               frameon=False)
    fig.suptitle("Docking envelope: targets by outcome (start at the origin, +; marker size "
                 "grows with |z|)", fontsize=10)
    save(fig, path)
