"""Campaigns (``auv-hil campaign``): grids and seeded random samples of offline closed-loop runs
over scenarios, seeds and varied quantities, in parallel over local cores or on a Dask
distributed cluster.

Varied keys (``--vary KEY=a:b:n``, n values from a to b; ``KEY=a:b:n:log`` spaces them
geometrically):

* ``noise``      factor on the scenario's INS sigma (all 12 channels)
* ``V_c``, ``beta_c``, ``d_c``   current speed (m/s), direction rate (rad/s), offset (m/s)
* ``added_mass``, ``damping``    factor on the controller model's added-mass / damping derivatives
* ``mismatch``   each added-mass and damping derivative of the controller's model off by a random
  factor in [1 - m, 1 + m] (seeded per run)
* ``ref_x``, ``ref_y``, ``ref_z``, ``ref_psi``  the final reference (m, m, m, rad)

``--envelope N`` samples N points of the docking envelope instead (``auv_hil.offline.envelope``).
Each run is judged by ``auv_hil.offline.metrics``: a run *diverges* on a roll-over, a runaway
from the target it is settling to, or a numerical failure, and is reported, never raised. A
steady offset (MPC3 under current) is not divergence: the final error shows it. Every random
source is seeded: run i of a grid point uses INS seed ``scenario seed + i``.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass

import numpy as np

from auv_hil.errors import ConfigError
from auv_hil.offline import envelope as env

KEYS = ("noise", "V_c", "beta_c", "d_c", "added_mass", "damping", "mismatch", "ref_x", "ref_y",
        "ref_z", "ref_psi")
REF_KEYS = (("ref_x", 0), ("ref_y", 1), ("ref_z", 2), ("ref_psi", 5))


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
    """One offline run: scenario, controller preset, varied values, seed index, and the run
    length (s; None: the scenario's)."""

    scenario: str
    controller: str
    params: tuple[tuple[str, float], ...]
    seed: int
    duration_s: float | None = None


def case_scenario(case: Case):
    """The scenario of a case: the named one with the case's current, final reference, INS
    noise factor, INS seed and run length."""
    from auv_hil.model.current import Current
    from auv_hil.model.scenario import load_scenario

    p = dict(case.params)
    sc = load_scenario(case.scenario)
    cur = sc.current
    if any(k in p for k in ("V_c", "beta_c", "d_c")):
        cur = Current("paper", p.get("V_c", cur.V_c), p.get("beta_c", cur.beta_c),
                      p.get("d_c", cur.d_c), cur.offset_on_heave)
    refs = sc.ref_etas.copy()
    for k, i in REF_KEYS:
        if k in p:
            refs[-1, i] = p[k]
    eta0 = sc.eta0.copy()
    if "init_psi" in p:            # the heading at the start, held until the step
        eta0[5] = p["init_psi"]
        refs[:-1, 5] = p["init_psi"]
    sc = sc.with_(current=cur, ref_etas=refs, eta0=eta0,
                  ins_sigma=sc.ins_sigma * p.get("noise", 1.0), seed=sc.seed + case.seed)
    if case.duration_s is not None:
        sc = sc.with_(duration_s=float(case.duration_s))
    elif any(k in p for k in env.BOUNDS):
        sc = sc.with_(duration_s=env.run_length(p))
    return sc


def run_case(case: Case) -> dict:
    """Run one case in this process; never raises for a diverging run."""
    from auv_hil.controllers import make_controller
    from auv_hil.model.dynamics import Model
    from auv_hil.model.vehicle import load_vehicle
    from auv_hil.offline.closed_loop import metrics, run_closed_loop

    p = dict(case.params)
    sc = case_scenario(case)
    veh = load_vehicle(sc.vehicle)
    per = None
    if p.get("mismatch", 0.0) > 0:
        rng = np.random.default_rng([sc.seed, 7919])
        keys = [*veh.added, *veh.damping]
        per = {k: 1.0 + p["mismatch"] * rng.uniform(-1, 1) for k in keys}
    ctrl_model = Model.from_vehicle(veh.scaled(p.get("added_mass", 1.0), p.get("damping", 1.0),
                                               per))
    out = {"scenario": case.scenario, "controller": case.controller, "params": p,
           "seed": sc.seed, "duration_s": sc.duration_s}
    try:
        ctrl = make_controller(case.controller, ctrl_model, sc.Ts)
        log = run_closed_loop(sc, Model.from_vehicle(veh), ctrl)
    except (ArithmeticError, ValueError) as exc:   # the run could not be set up or started
        out.update({"rmse": None, "final_error": None, "peak_error": None,
                    "peak_attitude": None, "settle_s": None, "qp_failures": None,
                    "saturated_s": None, "diverged": True, "divergence_reason": "numerical",
                    "diverged_at_s": 0.0, "error": str(exc)[:200]})
        return out
    out.update(metrics(log))
    out["qp_failures"] = int(log.qp_failures)
    out["saturated_s"] = float(log.saturated_steps * sc.Ts)
    if log.failure:
        out["error"] = log.failure[:200]
    return out


def build_cases(scenarios: list[str], controllers: list[str], seeds: int,
                vary: list[tuple[str, list[float]]],
                points: list[dict[str, float]] | None = None,
                duration_s: float | None = None) -> list[Case]:
    """scenarios x controllers x (product of the varied values) x sample points x seeds.

    ``points`` (from ``envelope.sample``) are sampled parameter sets: point j with seed index
    s runs on INS seed offset ``j * seeds + s``, so every run of the set has its own noise."""
    keys = [k for k, _ in vary]
    grids = list(itertools.product(*[v for _, v in vary])) if vary else [()]
    pts = points if points is not None else [{}]
    clash = set(keys) & {k for pt in pts for k in pt}
    if clash:
        raise ConfigError(f"--vary {', '.join(sorted(clash))}: sampled by --envelope already")
    return [Case(sc, c, tuple(zip(keys, g, strict=True)) + tuple(pt.items()),
                 j * seeds + s, duration_s)
            for sc in scenarios for c in controllers for g in grids
            for j, pt in enumerate(pts) for s in range(seeds)]


def execute(cases: list[Case], workers: int | None = None,
            dask_scheduler: str | None = None, progress: bool = False) -> list[dict]:
    """Run the cases in parallel (local processes, or a Dask cluster); order preserved. With
    ``progress``, a bar of runs done with its ETA on stderr (``auv_hil.service.progress``)."""
    from auv_hil.service.progress import bar
    results: list[dict | None] = [None] * len(cases)
    with bar(len(cases), "campaign", "run", progress) as done:
        if dask_scheduler:
            from dask.distributed import Client, as_completed
            with Client(dask_scheduler, timeout=30) as client:
                futs = client.map(run_case, cases, pure=False)
                index = {f.key: i for i, f in enumerate(futs)}
                for fut in as_completed(futs):
                    results[index[fut.key]] = fut.result()
                    done.update(1)
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed
            workers = workers or os.cpu_count() or 1
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futs = {pool.submit(run_case, c): i for i, c in enumerate(cases)}
                for fut in as_completed(futs):
                    results[futs[fut]] = fut.result()
                    done.update(1)
    return [r for r in results if r is not None]


def _pct(vals: list[float]) -> dict[str, float | None]:
    if not vals:
        return {"median": None, "p95": None}
    return {"median": float(np.median(vals)), "p95": float(np.percentile(vals, 95))}


def summarise(runs: list[dict]) -> list[dict]:
    """Per scenario, controller and grid point: divergence rate, median and p95 of RMSE and
    final error over the runs that have them."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        key = (r["scenario"], r["controller"], tuple(sorted(r["params"].items())))
        groups.setdefault(key, []).append(r)
    out = []
    for (sc, ctrl, params), rs in groups.items():
        ok = [r for r in rs if r["rmse"] is not None]
        axes = list(ok[0]["rmse"]) if ok else []
        out.append({"scenario": sc, "controller": ctrl, "params": dict(params), "n": len(rs),
                    "divergence_rate": sum(r["diverged"] for r in rs) / len(rs),
                    "rmse": {a: _pct([r["rmse"][a] for r in ok]) for a in axes},
                    "final_error": {a: _pct([r["final_error"][a] for r in ok]) for a in axes}})
    return out


def noise_margin(summary: list[dict], min_stable: float = 0.95) -> dict[str, float | None]:
    """Per controller (``scenario/controller`` when there are several scenarios): the largest
    noise factor up to which every grid point kept at least ``min_stable`` of its seeds stable
    (None if even the smallest did not)."""
    out: dict[str, float | None] = {}
    scs = {s.get("scenario") for s in summary}
    for sc, ctrl in sorted({(s.get("scenario"), s["controller"]) for s in summary}, key=str):
        pts = sorted((s["params"]["noise"], s["divergence_rate"]) for s in summary
                     if s["controller"] == ctrl and s.get("scenario") == sc
                     and "noise" in s["params"])
        best = None
        for noise, rate in pts:
            if rate > 1 - min_stable:
                break
            best = noise
        out[ctrl if len(scs) == 1 else f"{sc}/{ctrl}"] = best
    return out


def pos_rmse(r: dict) -> float:
    """3-D position RMSE (mm) of one run's RMSE dict."""
    return math.sqrt(r["x_mm"] ** 2 + r["y_mm"] ** 2 + r["z_mm"] ** 2)


def plot(report: dict, path: str) -> None:
    """Against the first varied quantity, one line per scenario and controller: position RMSE
    (median over the runs that did not diverge, 5-95 % band) and the divergence rate."""
    from auv_hil.offline.figures import pyplot, save
    plt = pyplot()

    if not report["vary"]:
        raise ConfigError("--plot needs at least one --vary quantity (or --envelope)")
    key = next(iter(report["vary"]))
    values = report["vary"][key]
    scenarios = report["scenarios"]
    fig, (ax, axd) = plt.subplots(1, 2, figsize=(12, 4.5))
    for sc, ctrl in itertools.product(scenarios, report["controllers"]):
        xs, med, lo, hi, rate = [], [], [], [], []
        for v in values:
            rs = [r for r in report["runs"] if r["controller"] == ctrl and r["scenario"] == sc
                  and math.isclose(r["params"][key], v)]
            good = [pos_rmse(r["rmse"]) for r in rs if not r["diverged"]]
            rate.append(100.0 * sum(r["diverged"] for r in rs) / max(len(rs), 1))
            if good:
                xs.append(v)
                med.append(np.median(good))
                lo.append(np.percentile(good, 5))
                hi.append(np.percentile(good, 95))
        label = ctrl if len(scenarios) == 1 else f"{ctrl} ({sc})"
        line, = ax.plot(xs, med, marker="o", label=label)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        axd.plot(values, rate, marker="o", color=line.get_color(), label=label)
    if min(values) > 0 and max(values) / min(values) > 20:
        ax.set_xscale("log")
        axd.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel("position RMSE / mm (median, 5-95 % band)")
    ax.set_title(f"{', '.join(scenarios)}: {report['seeds']} seeds per point")
    axd.axhline(5.0, color="grey", linestyle="--", linewidth=0.8)
    axd.set_xlabel(key)
    axd.set_ylabel("diverged runs / % (dashed: 5 %)")
    axd.set_title("divergence rate")
    ax.legend()
    fig.tight_layout()
    save(fig, path)


def campaign(scenario: str | list[str], controllers: list[str], seeds: int,
             vary: list[tuple[str, list[float]]], workers: int | None = None,
             dask_scheduler: str | None = None, envelope: dict | None = None,
             duration_s: float | None = None, progress: bool = False) -> dict:
    """Run a campaign and return the report: runs, summary, the noise margin if noise is
    varied, and the envelope table if ``envelope`` (``{"n", "seed", "sampler"}``) is given.
    ``scenario``: one name or path, or several (each run on every one). ``progress``: a bar
    with the ETA on stderr."""
    from auv_hil.model.scenario import load_scenario
    from auv_hil.offline import metrics as mt

    if seeds < 1:
        raise ConfigError("--seeds must be >= 1")
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration must be > 0 s, got {duration_s}")
    scenarios = [scenario] if isinstance(scenario, str) else list(scenario)
    if not scenarios:
        raise ConfigError("--scenario: give at least one scenario")
    for sc in scenarios:
        load_scenario(sc)  # fail early, in this process, on a bad scenario
    points = None
    if envelope is not None:
        points = env.sample(envelope["n"], envelope.get("seed", 0),
                            envelope.get("sampler", "sobol"))
    cases = build_cases(scenarios, controllers, seeds, vary, points, duration_s)
    runs = execute(cases, workers, dask_scheduler, progress)
    report = {"scenario": ",".join(scenarios), "scenarios": scenarios,
              "controllers": controllers, "seeds": seeds, "duration_s": duration_s,
              "vary": {k: v for k, v in vary},
              "diverged_if": {"roll-over": f"tilt above {mt.ROLLOVER_TILT_RAD:.4f} rad",
                              "broached": "came up through the sea surface while the target "
                              "was under water",
                              "runaway": f"farther from the target of its segment than at the "
                              f"step, plus {mt.RUNAWAY_M} m",
                              "numerical": "the plant's state not finite, or the run could not "
                              "start"},
              "runs": runs}
    if envelope is not None:
        report["envelope"] = {**env.BOUNDS_DOC, "n": envelope["n"],
                              "seed": envelope.get("seed", 0),
                              "sampler": envelope.get("sampler", "sobol")}
        report["envelope_summary"] = env.summarise(runs)
    if vary or envelope is None:
        report["summary"] = summarise(runs)
    if any(k == "noise" for k, _ in vary):
        report["noise_margin"] = noise_margin(report["summary"])
    return report
