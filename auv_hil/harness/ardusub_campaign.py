"""``auv-hil campaign --autopilot ardusub --ardusub-sitl FW``: the BlueROV2 envelope flown
through ArduSub's own firmware, several firmware instances at once.

Cases (:func:`cases`, a scrambled Sobol' sample from ``scipy.stats.qmc``, seeded): from rest
at the EKF's start (x = y = 0, heading 0) at an initial depth in [0.5, 5] m, a target
x, y in [-3, 3] m, z in [-1, 1] m from the start but never shallower than 0.5 m (clipped), and
a heading anywhere in (-pi, pi]; a constant current of speed in [0, 0.3] m/s at a direction in
(-pi, pi] (body frame, the scenario files' convention). Each case is the base scenario (its
vehicle, Ts, navigation) with these replaced, written as a TOML file, and runs
``STEP_SETTLE_S`` longer than ``mpc1-robust``'s planned approach to it.

Every case runs for every controller (``mpc1-robust``, ``ardusub-guided``, ...) and navigation
set-up (``gps``, ``dvl``) on the same firmware: a session each
(``auv_hil.harness.ardusub_sitl``), ``instances`` of them at once, each on a firmware instance
I of its own (ports 9002 + 10 I; the first free ones), alternating the CPU the firmware and
plant share. The summary per
(controller, navigation): median and p95 of the position RMSE (the 3-D RMS of the x, y, z
RMSEs, mm) and of the final position error (worst axis, mm), the estimator's final error, and
the divergence and broach rates. A session that fails (a port taken, a process that would not
start: no run) is listed with its error and counted apart (``failed_sessions``), never as a
divergence.
"""

from __future__ import annotations

import json
import math
import subprocess
import tempfile
import threading
import tomllib
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.model.scenario import load_scenario

BOUNDS: dict[str, tuple[float, float]] = {
    "ref_x": (-3.0, 3.0),            # m, from the start
    "ref_y": (-3.0, 3.0),            # m
    "ref_dz": (-1.0, 1.0),           # m, from the initial depth
    "ref_psi": (-math.pi, math.pi),  # rad
    "depth0": (0.5, 5.0),            # m, initial depth
    "current": (0.0, 0.3),           # m/s
    "current_dir": (-math.pi, math.pi),  # rad, body frame
}
MIN_DEPTH = 0.5         # m: no target shallower
STEP_SETTLE_S = 20.0    # s after the planned approach (judged over its last 5 s)


def cases(n: int, seed: int = 0) -> list[dict[str, float]]:
    """n cases of the BlueROV2 envelope (module docstring), seeded."""
    from scipy.stats import qmc

    if n < 1:
        raise ConfigError(f"campaign: give --envelope N >= 1 cases, got {n}")
    eng = qmc.Sobol(d=len(BOUNDS), scramble=True, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        u = eng.random(n)
    lo, hi = zip(*BOUNDS.values(), strict=True)
    out = []
    for row in qmc.scale(u, lo, hi):
        c = {k: float(v) for k, v in zip(BOUNDS, row, strict=True)}
        c["ref_z"] = max(c["depth0"] + c["ref_dz"], MIN_DEPTH)
        c["ref_psi"] = math.pi if c["ref_psi"] <= -math.pi else c["ref_psi"]   # (-pi, pi]
        out.append(c)
    return out


def duration(case: dict[str, float]) -> float:
    """Run length (s): ``mpc1-robust``'s planned approach to the case's target, plus
    ``STEP_SETTLE_S``."""
    from auv_hil.controllers.approach import planned_duration

    start = np.array([0.0, 0.0, case["depth0"], 0.0, 0.0, 0.0])
    goal = np.array([case["ref_x"], case["ref_y"], case["ref_z"], 0.0, 0.0, case["ref_psi"]])
    return planned_duration(start, goal) + STEP_SETTLE_S


def case_toml(base: str, case: dict[str, float], i: int) -> str:
    """The scenario file of case ``i``: the base scenario file's own text with the start, the
    target, the current and the duration replaced."""
    sc = load_scenario(base)
    data = tomllib.loads(Path(sc.path).read_text())
    v = case["current"]
    cur = [v * math.cos(case["current_dir"]), v * math.sin(case["current_dir"]), 0.0]
    lines = [f'name = "{sc.name}-case{i:03d}"', f'vehicle = "{sc.vehicle}"',
             f"duration_s = {duration(case):.3f}", f"Ts = {sc.Ts!r}",
             f"physics_rate_hz = {sc.physics_rate_hz!r}", f"seed = {sc.seed + i}",
             "[initial]", f"eta = [0.0, 0.0, {case['depth0']!r}, 0.0, 0.0, 0.0]",
             "nu = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "[[reference]]", "t = 0.0",
             f"eta = [{case['ref_x']!r}, {case['ref_y']!r}, {case['ref_z']!r}, 0.0, 0.0, "
             f"{case['ref_psi']!r}]",
             "[current]", 'kind = "constant"', f"velocity = [{cur[0]!r}, {cur[1]!r}, 0.0]"]
    if "ins" in data:
        ins = data["ins"]
        lines += ["[ins]", f"sigma = {list(ins['sigma'])!r}",
                  f"noise = {str(ins['noise']).lower()}", f"rate_hz = {ins['rate_hz']!r}"]
    if "navigation" in data:
        lines += [_nav_toml(data["navigation"])]
    return "\n".join(lines) + "\n"


def _nav_toml(nav: dict) -> str:
    def fig(d: dict) -> str:
        src = d["source"].replace("\\", "\\\\").replace('"', '\\"')
        return f'{{ value = {d["value"]!r}, unit = "{d["unit"]}", source = "{src}" }}'
    out = ["[navigation]", f'default = "{nav["default"]}"', "[navigation.dvl]"]
    out += [f"{k} = {fig(v)}" for k, v in nav["dvl"].items()]
    out += ["[navigation.fix]", f'kind = "{nav["fix"]["kind"]}"']
    out += [f"{k} = {fig(v)}" for k, v in nav["fix"].items() if k != "kind"]
    return "\n".join(out)


START_TRIES = 3     # a session whose ports were taken meanwhile is started again


def _start_failure(error: str | None) -> bool:
    """Whether a session failed to start because a port it was given was taken meanwhile
    (other work on the machine): that is no run, and it is tried again on another instance."""
    return error is not None and "cannot bind" in error


def _load_rows(path: str) -> list[dict]:
    """The rows a campaign appended to ``path`` (none if it does not exist)."""
    p = Path(path)
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]


def _instance(taken: set[int]) -> int:
    """A firmware instance whose ports are free now and that none of our sessions holds (the
    firmware binds its ports only once started; other work on the machine may hold some)."""
    from auv_hil.harness.ardusub_firmware import free_instance

    first = 1
    while True:
        inst = free_instance(first)
        if inst not in taken:
            return inst
        first = inst + 1


def _summary(rows: list[dict]) -> dict:
    def stats(vals):
        v = np.array([x for x in vals if x is not None and math.isfinite(x)], float)
        if len(v) == 0:
            return {"median": None, "p95": None}
        return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}
    failed = [r for r in rows if r.get("error") is not None]
    rows = [r for r in rows if r.get("error") is None]
    ok = [r for r in rows if not r["diverged"]]
    return {"cases": len(rows), "failed_sessions": len(failed),
            "diverged": sum(r["diverged"] for r in rows),
            "divergence_rate": sum(r["diverged"] for r in rows) / max(len(rows), 1),
            "broached": sum(bool(r.get("broached")) for r in rows),
            "rmse_mm": stats([r["rmse_pos_mm"] for r in ok]),
            "final_mm": stats([r["final_pos_mm"] for r in ok]),
            "estimator_mm": stats([r["estimator_pos_mm"] for r in ok])}


def _row(res: dict, case_i: int, controller: str, navigation: str) -> dict:
    rm, fe, ee = res["rmse"], res["final_error"], res["estimator_error"]
    return {"case": case_i, "controller": controller, "navigation": navigation,
            "rmse_pos_mm": math.sqrt(rm["x_mm"] ** 2 + rm["y_mm"] ** 2 + rm["z_mm"] ** 2),
            "rmse_mm": {k: rm[k] for k in ("x_mm", "y_mm", "z_mm")},
            "final_pos_mm": max(fe["x_mm"], fe["y_mm"], fe["z_mm"]),
            "final_psi_mrad": fe["psi_mrad"],
            "estimator_pos_mm": (None if ee["x_mm"] is None
                                 else max(ee["x_mm"], ee["y_mm"], ee["z_mm"])),
            "diverged": bool(res["diverged"]), "broached": bool(res["broached"]),
            "speedup": res["real_time_factor"], "wall_s": res["session_wall_s"],
            # a second firmware on our plant's port shows here (restarts, gaps, refusals)
            "plant": {k: res["services"]["plant"].get(k) for k in
                      ("restarts", "frames_gap", "refused", "resends")},
            "estimator_missing": res.get("estimator_missing"),
            "error": None}


def run_campaign(firmware: str, scenario: str, controllers: list[str], navigations: list[str],
                 n: int, seed: int = 0, instances: int = 2, speedup: float | None = None,
                 on_done=None, runs_file: str | None = None) -> dict:
    """Every case for every controller and navigation set-up (module docstring); the report:
    ``cases``, ``runs`` (one row each) and ``summary`` (per controller and navigation). With
    ``runs_file`` each row is appended there as it ends (JSON lines), and the runs it already
    holds (same cases: same n and seed) are not run again: a campaign cut short resumes."""
    from auv_hil.harness import ardusub_sitl as fw
    from auv_hil.harness.ardusub_procs import default_cpus

    if instances < 1:
        raise ConfigError(f"campaign: -I/--instances must be >= 1, got {instances}")
    pts = cases(n, seed)
    cpus = default_cpus()
    jobs = [(i, c, nv) for i in range(n) for nv in navigations for c in controllers]
    done_rows = _load_rows(runs_file) if runs_file else []
    done = {(r["case"], r["controller"], r["navigation"]) for r in done_rows
            if r.get("error") is None}
    jobs = [j for j in jobs if j not in done]
    slots = list(range(instances))
    in_use: set[int] = set()          # firmware instances our sessions hold
    lock = threading.Lock()
    rows: list[dict] = [r for r in done_rows if r.get("error") is None]
    with tempfile.TemporaryDirectory(prefix="auv-hil-fwcamp-") as tmp:
        files = []
        for i, c in enumerate(pts):
            p = Path(tmp) / f"case{i:03d}.toml"
            p.write_text(case_toml(scenario, c, i))
            files.append(str(p))

        def one(job):
            for attempt in range(START_TRIES):
                row = attempt_one(job)
                if not _start_failure(row.get("error")) or attempt == START_TRIES - 1:
                    break
            row["attempts"] = attempt + 1
            with lock:
                rows.append(row)
                if runs_file:
                    with open(runs_file, "a") as fh:
                        fh.write(json.dumps(row) + "\n")
                if on_done is not None:
                    on_done(row)
            return row

        def attempt_one(job):
            i, ctrl, nv = job
            with lock:
                slot = slots.pop(0)
                inst = _instance(in_use)
                in_use.add(inst)
            try:
                physics, bridge = (cpus if slot % 2 == 0 else cpus[::-1])
                opt = fw.ArduSubSitlOptions(
                    firmware, controller=ctrl, scenario=files[i], navigation=nv,
                    speedup=speedup or fw.DEFAULT_SPEEDUP, instance=inst,
                    cpus=(physics, bridge))
                try:
                    row = _row(fw.run_ardusub_sitl(opt), i, ctrl, nv)
                except (ServiceError, OSError, subprocess.SubprocessError) as exc:
                    # the session failed (no run): counted apart from divergence
                    row = {"case": i, "controller": ctrl, "navigation": nv, "diverged": None,
                           "broached": None, "rmse_pos_mm": None, "final_pos_mm": None,
                           "estimator_pos_mm": None, "error": f"{type(exc).__name__}: {exc}"}
            finally:
                with lock:
                    slots.append(slot)
                    in_use.discard(inst)
            return row

        with ThreadPoolExecutor(max_workers=instances) as ex:
            list(ex.map(one, jobs))
    rows.sort(key=lambda r: (r["case"], r["navigation"], r["controller"]))
    summary = [{"controller": c, "navigation": nv,
                **_summary([r for r in rows if r["controller"] == c and r["navigation"] == nv])}
               for nv in navigations for c in controllers]
    return {"firmware": firmware, "scenario": scenario, "seed": seed, "instances": instances,
            "bounds": {k: list(v) for k, v in BOUNDS.items()}, "min_depth_m": MIN_DEPTH,
            "cases": pts, "runs": rows, "summary": summary}


def _m(s: dict, k: str, fmt: str = ".1f") -> str:
    v = s[k]
    return " / ".join("n/a" if v[q] is None else format(v[q], fmt) for q in ("median", "p95"))


def table(rep: dict) -> str:
    """The campaign's table (markdown), a row per controller and navigation set-up."""
    out = ["| controller | navigation | cases | RMSE mm (median / p95) | final error mm "
           "(median / p95) | estimator error mm (median / p95) | diverged | broached |",
           "|---|---|---|---|---|---|---|---|"]
    for s in rep["summary"]:
        out.append(f"| {s['controller']} | {s['navigation']} | {s['cases']} | "
                   f"{_m(s, 'rmse_mm')} | {_m(s, 'final_mm', '.2f')} | "
                   f"{_m(s, 'estimator_mm', '.2f')} | {s['divergence_rate']:.0%} | "
                   f"{s['broached']} |")
    return "\n".join(out)
