"""The tracking campaign (``auv-hil campaign --tracking N``): docks that move, followed in-process.

A seeded Sobol' sample of moving docks, a third each (``KINDS``):

* **line**: the dock drifts in a straight line at 0.05-0.3 m/s, in any horizontal direction,
  climbing or sinking at up to 0.3 rad, facing any heading;
* **circle**: radius 2-10 m at 0.1-0.3 m/s, turning either way from any course, its heading
  on the tangent (so it crosses +-pi on the way round);
* **heave**: +-0.3 m at 0.05-0.2 Hz, facing any heading;

each under a constant current of up to 0.5 m/s from any direction (body frame, as the
scenarios have it), at both INS levels (``max-current``, ``max-current-realistic-ins``: the
Naminow-D 10 m down). The vehicle starts docked and at rest; the dock moves from t = 0 to
``MOTION_S`` and then stands still to ``DURATION_S``. Each case runs twice: with the dock's
velocity given to the controller (``given``, as an operator's velocity fields give it) and
from its poses alone at the control rate, 10 Hz (``positions``).

Judged on the dock's true motion (``Scenario.eta_ref``):

* ``rms_pos_mm``, ``rms_yaw_mrad``: RMS position error (3-D) and RMS yaw error (wrapped) from
  ``FOLLOW_FROM_S`` (15 s of following) to the end of the motion;
* ``final_error``: after it stops, mean |error| per axis over the last 5 s (the still dock);
* ``diverged``: the run's own divergence (numerical, roll-over, broached), or a position error
  above ``RUNAWAY_M`` while following; ``peak_tilt_ok``: |phi|, |theta| <= 0.5 rad throughout.
"""

from __future__ import annotations

import math
import os
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from auv_hil.errors import ConfigError

KINDS = ("line", "circle", "heave")
SCENARIOS = ("max-current", "max-current-realistic-ins")
MODES = ("given", "positions")
MOTION_S = 30.0
DURATION_S = 45.0
FOLLOW_FROM_S = 15.0
RUNAWAY_M = 2.0
TILT_RAD = 0.5


@dataclass(frozen=True)
class TrackCase:
    """One dock motion for one controller, INS level and feed-forward mode; ``overrides`` are
    tuning fields of the controller's preset, (name, value) pairs (``make_controller``: they
    replace the fields after any vehicle scaling), for a sweep (``tools/noise_floor.py``);
    the campaign uses the presets as they are."""

    index: int
    kind: str
    params: tuple[tuple[str, float], ...]
    scenario: str
    controller: str
    mode: str
    overrides: tuple[tuple[str, object], ...] = ()


def sample(n: int, seed: int = 0) -> list[tuple[str, dict[str, float]]]:
    """n dock motions (kind, parameters): the kinds in turn, each drawn from its own
    scrambled Sobol' sequence (scipy.stats.qmc) of 7 dimensions, seeded."""
    from scipy.stats import qmc

    if n < 1:
        raise ConfigError(f"--tracking must be >= 1, got {n}")
    per = [len(range(i, n, len(KINDS))) for i in range(len(KINDS))]
    draws = {}
    for i, kind in enumerate(KINDS):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            draws[kind] = qmc.Sobol(d=7, scramble=True, seed=seed * 7 + i).random(max(per[i], 1))
    out, used = [], dict.fromkeys(KINDS, 0)
    for j in range(n):
        kind = KINDS[j % len(KINDS)]
        u = draws[kind][used[kind]]
        used[kind] += 1
        cur_speed, cur_dir = 0.5 * u[5], math.pi * (2 * u[6] - 1)
        p = {"current_u": cur_speed * math.cos(cur_dir),
             "current_v": cur_speed * math.sin(cur_dir), "psi": math.pi * (2 * u[4] - 1)}
        if kind == "line":
            speed, course = 0.05 + 0.25 * u[0], math.pi * (2 * u[1] - 1)
            climb = 0.3 * (2 * u[2] - 1)
            p.update(vx=speed * math.cos(climb) * math.cos(course),
                     vy=speed * math.cos(climb) * math.sin(course), vz=speed * math.sin(climb))
        elif kind == "circle":
            p.update(radius=2.0 + 8.0 * u[0], speed=0.1 + 0.2 * u[1],
                     course=math.pi * (2 * u[2] - 1), turn=1.0 if u[3] < 0.5 else -1.0)
            p["psi"] = p["course"]
        else:
            p.update(amplitude=0.3, frequency=0.05 + 0.15 * u[0])
        out.append((kind, p))
    return out


def case_scenario(case: TrackCase):
    """The scenario of a case: the INS level's scenario with the dock's motion and current."""
    from auv_hil.model.current import Current
    from auv_hil.model.motion import Motion
    from auv_hil.model.scenario import load_scenario

    p = dict(case.params)
    base = load_scenario(case.scenario)
    pose = np.array([0, 0, 0, 0, 0, p["psi"]])
    if case.kind == "line":
        m = Motion("line", 0.0, MOTION_S, velocity=(p["vx"], p["vy"], p["vz"]))
    elif case.kind == "circle":
        m = Motion("circle", 0.0, MOTION_S, radius=p["radius"], speed=p["speed"],
                   turn=p["turn"], tangent=True, course=p["course"])
    else:
        m = Motion("heave", 0.0, MOTION_S, amplitude=p["amplitude"], frequency=p["frequency"])
    return base.with_(name=f"track-{case.kind}-{case.index}", duration_s=DURATION_S,
                      eta0=pose, ref_times=np.array([0.0]), ref_etas=pose[None, :],
                      motions=(m,), seed=base.seed + case.index,
                      current=Current("constant", velocity=(p["current_u"], p["current_v"], 0.0)))


def run_case(case: TrackCase) -> dict:
    """One tracking run in this process (never raises for a diverging run)."""
    from auv_hil.controllers import make_controller
    from auv_hil.model.dynamics import Model
    from auv_hil.model.vehicle import load_vehicle
    from auv_hil.offline.closed_loop import run_closed_loop
    from auv_hil.offline.metrics import errors, metrics

    sc = case_scenario(case)
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    out = {"index": case.index, "kind": case.kind, "params": dict(case.params),
           "scenario": case.scenario, "controller": case.controller, "mode": case.mode}
    ctrl = make_controller(case.controller, model, sc.Ts, **dict(case.overrides))
    log = run_closed_loop(sc, model, ctrl, give_velocity=case.mode == "given")
    m = metrics(log)
    e = errors(log.x, log.ref)
    fol = (log.t >= FOLLOW_FROM_S) & (log.t <= MOTION_S)
    pos = np.linalg.norm(e[:, :3], axis=1)
    runaway = bool(np.any(pos[log.t >= FOLLOW_FROM_S] > RUNAWAY_M))
    out.update({
        "rms_pos_mm": float(np.sqrt(np.mean(pos[fol] ** 2)) * 1e3) if fol.any() else None,
        "rms_yaw_mrad": float(np.sqrt(np.mean(e[fol, 5] ** 2)) * 1e3) if fol.any() else None,
        "final_error": m["final_error"], "peak_attitude": m["peak_attitude"],
        "peak_tilt_ok": bool(m["peak_attitude"]["roll_rad"] <= TILT_RAD
                             and m["peak_attitude"]["pitch_rad"] <= TILT_RAD),
        "diverged": bool(m["diverged"] or runaway or log.failure is not None),
        "divergence_reason": m["divergence_reason"] or ("runaway" if runaway else None),
    })
    return out


def build_cases(n: int, controllers: list[str], seed: int = 0,
                scenarios: tuple[str, ...] = SCENARIOS) -> list[TrackCase]:
    motions = sample(n, seed)
    return [TrackCase(i, kind, tuple(sorted(p.items())), sc, ctrl, mode)
            for i, (kind, p) in enumerate(motions) for sc in scenarios
            for ctrl in controllers for mode in MODES]


def execute(cases: list[TrackCase], workers: int | None = None) -> list[dict]:
    """Run the cases on local processes, order preserved."""
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        return [run_case(c) for c in cases]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_case, cases, chunksize=4))


def summarise(runs: list[dict]) -> list[dict]:
    """Per INS level, controller and mode: the medians and worst of the tracking errors,
    divergence, tilt and the still dock afterwards."""
    out = []
    keys = sorted({(r["scenario"], r["controller"], r["mode"]) for r in runs},
                  key=lambda k: (k[0], k[2], k[1]))
    for sc, ctrl, mode in keys:
        rs = [r for r in runs if (r["scenario"], r["controller"], r["mode"]) == (sc, ctrl, mode)]
        pos = np.array([r["rms_pos_mm"] for r in rs], float)
        yaw = np.array([r["rms_yaw_mrad"] for r in rs], float)
        fin_p = np.array([max(r["final_error"][a] for a in ("x_mm", "y_mm", "z_mm")) for r in rs])
        fin_a = np.array([max(r["final_error"][a] for a in ("phi_mrad", "theta_mrad", "psi_mrad"))
                          for r in rs])
        out.append({"scenario": sc, "controller": ctrl, "mode": mode, "n": len(rs),
                    "divergence_rate": sum(r["diverged"] for r in rs) / len(rs),
                    "tilt_ok": sum(r["peak_tilt_ok"] for r in rs),
                    "rms_pos_mm": _stats(pos), "rms_yaw_mrad": _stats(yaw),
                    "still_docked": int(np.sum((fin_p < 5.0) & (fin_a < 5.0))),
                    "final_pos_mm_max": float(np.nanmax(fin_p)),
                    "final_att_mrad_max": float(np.nanmax(fin_a))})
    return out


def _stats(v: np.ndarray) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": math.nan, "p95": math.nan, "max": math.nan}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def table(summary: list[dict]) -> str:
    """The tracking table (markdown), one row per INS level, mode and controller."""
    lines = ["| scenario | velocity | controller | runs | diverged | tilt <= 0.5 rad | RMS pos. mm "
             "median / p95 / max | RMS yaw mrad median / p95 / max | still dock < 5 mm & 5 mrad "
             "(worst mm / mrad) |", "|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        p, y = s["rms_pos_mm"], s["rms_yaw_mrad"]
        lines.append(
            f"| {s['scenario']} | {s['mode']} | {s['controller']} | {s['n']} | "
            f"{100 * s['divergence_rate']:.1f} % | {s['tilt_ok']} | "
            f"{p['median']:.2f} / {p['p95']:.2f} / {p['max']:.2f} | "
            f"{y['median']:.2f} / {y['p95']:.2f} / {y['max']:.2f} | {s['still_docked']} "
            f"({s['final_pos_mm_max']:.2f} / {s['final_att_mrad_max']:.2f}) |")
    lines += ["", f"RMS from {FOLLOW_FROM_S:g} s of following to the end of the motion "
              f"({MOTION_S:g} s), against the dock's true motion; the still dock: mean |error| "
              f"per axis over the last 5 s of {DURATION_S:g}."]
    return "\n".join(lines)


def tracking(n: int, controllers: list[str], seed: int = 0, workers: int | None = None) -> dict:
    """The campaign: cases, runs and summary (JSON-ready)."""
    runs = execute(build_cases(n, controllers, seed), workers)
    return {"tracking": {"n": n, "seed": seed, "motion_s": MOTION_S, "duration_s": DURATION_S,
                         "follow_from_s": FOLLOW_FROM_S}, "controllers": controllers,
            "runs": runs, "tracking_summary": summarise(runs)}
