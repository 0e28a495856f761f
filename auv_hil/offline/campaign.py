"""Campaigns (``auv-hil campaign``): grids of offline closed-loop runs over seeds and varied
quantities, in parallel over local cores or on a Dask distributed cluster.

Varied keys (``--vary KEY=a:b:n``, n values from a to b; ``KEY=a:b:n:log`` spaces them
geometrically):

* ``noise``      factor on the scenario's INS sigma (all 12 channels)
* ``V_c``, ``beta_c``, ``d_c``   current speed (m/s), direction rate (rad/s), offset (m/s)
* ``added_mass``, ``damping``    factor on the controller model's added-mass / damping derivatives
* ``mismatch``   each added-mass and damping derivative of the controller's model off by a random
  factor in [1 - m, 1 + m] (seeded per run)
* ``ref_x``, ``ref_y``, ``ref_psi``  the final reference (m, m, rad)

A run *diverges* when it fails numerically (non-finite state, pitch singularity) or its error
ever exceeds ``DIVERGED_POS_M`` in position or ``DIVERGED_ATT_RAD`` in attitude (the vehicle ran
away or rolled over). A steady offset (MPC3 under current) is not divergence: the final error
shows it. Every random source is seeded: run i of a grid point uses INS seed ``seed0 + i``.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from auv_hil.errors import ConfigError

KEYS = ("noise", "V_c", "beta_c", "d_c", "added_mass", "damping", "mismatch", "ref_x", "ref_y",
        "ref_psi")
DIVERGED_POS_M = 2.0
DIVERGED_ATT_RAD = 1.0


def parse_vary(text: str) -> tuple[str, list[float]]:
    """``KEY=a:b:n[:log]`` -> (KEY, n values from a to b, evenly or geometrically spaced)."""
    try:
        key, rng = text.split("=", 1)
        parts = rng.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
            raise ValueError
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        geometric = len(parts) == 4
    except ValueError:
        raise ConfigError(f"--vary {text!r}: expected KEY=a:b:n[:log], e.g. noise=0.5:2:4"
                          ) from None
    if key not in KEYS:
        raise ConfigError(f"--vary {text!r}: unknown key {key!r}; choose from {', '.join(KEYS)}")
    if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(f"--vary {text!r}: need finite bounds and n >= 1")
    if geometric and not (a > 0 and b > 0):
        raise ConfigError(f"--vary {text!r}: log spacing needs bounds > 0")
    vals = np.geomspace(a, b, n) if geometric else np.linspace(a, b, n)
    return key, [float(v) for v in vals]


@dataclass(frozen=True)
class Case:
    """One offline run: scenario, controller preset, varied values, seed index."""

    scenario: str
    controller: str
    params: tuple[tuple[str, float], ...]
    seed: int


def run_case(case: Case) -> dict:
    """Run one case in this process; never raises for a diverging run."""
    from auv_hil.controllers import make_controller
    from auv_hil.model.current import Current
    from auv_hil.model.dynamics import Model
    from auv_hil.model.scenario import load_scenario
    from auv_hil.model.vehicle import load_vehicle
    from auv_hil.offline.closed_loop import metrics, run_closed_loop

    p = dict(case.params)
    sc = load_scenario(case.scenario)
    cur = sc.current
    if any(k in p for k in ("V_c", "beta_c", "d_c")):
        cur = Current("paper", p.get("V_c", cur.V_c), p.get("beta_c", cur.beta_c),
                      p.get("d_c", cur.d_c), cur.offset_on_heave)
    refs = sc.ref_etas.copy()
    for k, i in (("ref_x", 0), ("ref_y", 1), ("ref_psi", 5)):
        if k in p:
            refs[-1, i] = p[k]
    sc = sc.with_(current=cur, ref_etas=refs, ins_sigma=sc.ins_sigma * p.get("noise", 1.0),
                  seed=sc.seed + case.seed)
    veh = load_vehicle(sc.vehicle)
    per = None
    if p.get("mismatch", 0.0) > 0:
        rng = np.random.default_rng([sc.seed, 7919])
        keys = [*veh.added, *veh.damping]
        per = {k: 1.0 + p["mismatch"] * rng.uniform(-1, 1) for k in keys}
    ctrl_model = Model.from_vehicle(veh.scaled(p.get("added_mass", 1.0), p.get("damping", 1.0),
                                               per))
    out = {"controller": case.controller, "params": p, "seed": sc.seed}
    try:
        ctrl = make_controller(case.controller, ctrl_model, sc.Ts)
        log = run_closed_loop(sc, Model.from_vehicle(veh), ctrl)
        out.update(metrics(log))
        out["qp_failures"] = int(log.qp_failures)
        out["saturated_s"] = float(log.saturated_steps * sc.Ts)
        err = np.abs(log.x[:, :6] - log.ref)
        out["diverged"] = bool(not np.all(np.isfinite(err)) or err[:, :3].max() > DIVERGED_POS_M
                               or err[:, 3:].max() > DIVERGED_ATT_RAD)
    except (ArithmeticError, ValueError) as exc:
        out.update({"rmse": None, "final_error": None, "qp_failures": None,
                    "saturated_s": None, "diverged": True, "error": str(exc)[:200]})
    return out


def build_cases(scenario: str, controllers: list[str], seeds: int,
                vary: list[tuple[str, list[float]]]) -> list[Case]:
    """The full grid: controllers x product of the varied values x seeds."""
    keys = [k for k, _ in vary]
    grids = list(itertools.product(*[v for _, v in vary])) if vary else [()]
    return [Case(scenario, c, tuple(zip(keys, g, strict=True)), s)
            for c in controllers for g in grids for s in range(seeds)]


def _progress(done: int, total: int) -> None:
    if sys.stderr.isatty() or os.environ.get("AUV_HIL_PROGRESS"):
        w = 30
        k = int(w * done / total)
        sys.stderr.write(f"\r[{'#' * k}{'.' * (w - k)}] {done}/{total} runs")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def execute(cases: list[Case], workers: int | None = None,
            dask_scheduler: str | None = None) -> list[dict]:
    """Run the cases in parallel (local processes, or a Dask cluster); order preserved."""
    results: list[dict | None] = [None] * len(cases)
    if dask_scheduler:
        from dask.distributed import Client, as_completed
        with Client(dask_scheduler, timeout=30) as client:
            futs = client.map(run_case, cases, pure=False)
            index = {f.key: i for i, f in enumerate(futs)}
            for n, fut in enumerate(as_completed(futs), 1):
                results[index[fut.key]] = fut.result()
                _progress(n, len(cases))
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed
        workers = workers or os.cpu_count() or 1
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = {pool.submit(run_case, c): i for i, c in enumerate(cases)}
            for n, fut in enumerate(as_completed(futs), 1):
                results[futs[fut]] = fut.result()
                _progress(n, len(cases))
    return [r for r in results if r is not None]


def _pct(vals: list[float]) -> dict[str, float | None]:
    if not vals:
        return {"median": None, "p95": None}
    return {"median": float(np.median(vals)), "p95": float(np.percentile(vals, 95))}


def summarise(runs: list[dict]) -> list[dict]:
    """Per controller and grid point: divergence rate, median and p95 of RMSE and final error
    over the runs that did not diverge numerically."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r["controller"], tuple(sorted(r["params"].items()))), []).append(r)
    out = []
    for (ctrl, params), rs in groups.items():
        ok = [r for r in rs if r["rmse"] is not None]
        axes = list(ok[0]["rmse"]) if ok else []
        out.append({"controller": ctrl, "params": dict(params), "n": len(rs),
                    "divergence_rate": sum(r["diverged"] for r in rs) / len(rs),
                    "rmse": {a: _pct([r["rmse"][a] for r in ok]) for a in axes},
                    "final_error": {a: _pct([r["final_error"][a] for r in ok]) for a in axes}})
    return out


def noise_margin(summary: list[dict], min_stable: float = 0.95) -> dict[str, float | None]:
    """Per controller: the largest noise factor up to which every grid point kept at least
    ``min_stable`` of its seeds stable (None if even the smallest did not)."""
    out: dict[str, float | None] = {}
    for ctrl in sorted({s["controller"] for s in summary}):
        pts = sorted((s["params"]["noise"], s["divergence_rate"]) for s in summary
                     if s["controller"] == ctrl and "noise" in s["params"])
        best = None
        for noise, rate in pts:
            if rate > 1 - min_stable:
                break
            best = noise
        out[ctrl] = best
    return out


def pos_rmse(r: dict) -> float:
    """3-D position RMSE (mm) of one run's RMSE dict."""
    return math.sqrt(r["x_mm"] ** 2 + r["y_mm"] ** 2 + r["z_mm"] ** 2)


def plot(report: dict, path: str) -> None:
    """Against the first varied quantity, one line per controller: position RMSE (median over
    the seeds that did not diverge, 5-95 % band) and the divergence rate."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not report["vary"]:
        raise ConfigError("--plot needs at least one --vary quantity")
    key = next(iter(report["vary"]))
    values = report["vary"][key]
    fig, (ax, axd) = plt.subplots(1, 2, figsize=(12, 4.5))
    for ctrl in report["controllers"]:
        xs, med, lo, hi, rate = [], [], [], [], []
        for v in values:
            rs = [r for r in report["runs"] if r["controller"] == ctrl
                  and math.isclose(r["params"][key], v)]
            good = [pos_rmse(r["rmse"]) for r in rs if not r["diverged"]]
            rate.append(100.0 * sum(r["diverged"] for r in rs) / max(len(rs), 1))
            if good:
                xs.append(v)
                med.append(np.median(good))
                lo.append(np.percentile(good, 5))
                hi.append(np.percentile(good, 95))
        line, = ax.plot(xs, med, marker="o", label=ctrl)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        axd.plot(values, rate, marker="o", color=line.get_color(), label=ctrl)
    if min(values) > 0 and max(values) / min(values) > 20:
        ax.set_xscale("log")
        axd.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel("position RMSE / mm (median, 5-95 % band)")
    ax.set_title(f"{report['scenario']}: {report['seeds']} seeds per point")
    axd.axhline(5.0, color="grey", linestyle="--", linewidth=0.8)
    axd.set_xlabel(key)
    axd.set_ylabel("diverged runs / % (dashed: 5 %)")
    axd.set_title("divergence rate")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def campaign(scenario: str, controllers: list[str], seeds: int,
             vary: list[tuple[str, list[float]]], workers: int | None = None,
             dask_scheduler: str | None = None) -> dict:
    """Run a campaign and return the report (runs, summary, and the noise margin if varied)."""
    if seeds < 1:
        raise ConfigError("--seeds must be >= 1")
    from auv_hil.model.scenario import load_scenario
    load_scenario(scenario)  # fail early, in this process, on a bad scenario
    runs = execute(build_cases(scenario, controllers, seeds, vary), workers, dask_scheduler)
    summary = summarise(runs)
    report = {"scenario": scenario, "controllers": controllers, "seeds": seeds,
              "vary": {k: v for k, v in vary}, "diverged_if": {
                  "position_error_m_above": DIVERGED_POS_M,
                  "attitude_error_rad_above": DIVERGED_ATT_RAD,
                  "or": "a numerical failure"},
              "runs": runs, "summary": summary}
    if any(k == "noise" for k, _ in vary):
        report["noise_margin"] = noise_margin(summary)
    return report
