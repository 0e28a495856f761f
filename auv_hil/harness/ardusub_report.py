"""The report of a firmware-in-the-loop session (``ardusub_sitl``): the metrics from the
plant's truth, ArduSub's estimate against that truth (``estimator_error``), divergence and
broach, the services' counters, and the printed table."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from auv_hil.errors import ServiceError
from auv_hil.harness.ardusub_firmware import firmware_params
from auv_hil.harness.ardusub_procs import log_tail
from auv_hil.offline.closed_loop import AXES, RunLog, metrics
from auv_hil.offline.metrics import broached_at, wrap

FINAL_WINDOW_S = 5.0
DIVERGED_POS_M = 2.0    # m beyond the start's own offset from the target, on some axis


def estimator_error(truth_t: np.ndarray, truth_x: np.ndarray, est_t: np.ndarray,
                    est_eta: np.ndarray, t_end: float,
                    window: float = FINAL_WINDOW_S) -> tuple[dict, str | None]:
    """Mean |estimate - truth| (mm, mrad) over the estimates in the last ``window`` s before
    ``t_end`` (vehicle time, s), truth interpolated at the estimates' times; keys of
    ``final_error``. Returns (errors, None), or (all None, why no estimate fell there)."""
    none = dict.fromkeys(AXES)
    ok = np.isfinite(truth_t)
    if not ok.any():
        return none, "the plant recorded no truth"
    if len(est_t) == 0:
        return none, "the bridge recorded no estimate: it never commanded"
    tt, tx = truth_t[ok], truth_x[ok, :6]
    sel = (est_t >= t_end - window) & (est_t <= t_end) & (est_t >= tt[0])
    if not sel.any():
        return none, (f"no estimate in the last {window:g} s before the end (t = {t_end:.1f} s "
                      f"of vehicle time): the bridge's {len(est_t)} estimates span "
                      f"{est_t[0]:.1f}-{est_t[-1]:.1f} s")
    out = {}
    for i, k in enumerate(AXES):
        truth = np.interp(est_t[sel], tt, np.unwrap(tx[:, i]) if i >= 3 else tx[:, i])
        e = est_eta[sel, i] - truth
        if i >= 3:
            e = wrap(e)
        out[k] = float(np.mean(np.abs(e)) * 1000.0)
    return out, None


def report(s: Any, wall: float) -> dict:
    """The report of ``s``, a finished ``ardusub_sitl.Session`` (not imported: that module
    imports this one), after ``wall`` s (see ``ardusub_sitl``'s module docstring)."""
    d_, sc = s.dir, s.sc
    ps = json.loads((d_ / "plant.json").read_text())
    bname = s.final_bridge
    if not (d_ / f"{bname}.json").exists():
        raise ServiceError(f"ardusub sitl: the {bname} wrote no stats: {log_tail(s.procs[bname])}")
    bs = json.loads((d_ / f"{bname}.json").read_text())
    rec = np.load(d_ / "rec.npz")
    if int(rec["frames"]) < sc.n_control:
        raise ServiceError(f"ardusub sitl: only {int(rec['frames'])} of {sc.n_control} control "
                           "periods ran")
    x = rec["x"].copy()   # angle errors wrapped to +-pi: whole turns (a bridge killed) are no error
    x[:, 3:6] = rec["ref"][:, 3:6] + wrap(x[:, 3:6] - rec["ref"][:, 3:6])
    log = RunLog(rec["t"], x, rec["ref"], rec["tau"], np.zeros(0))
    m = metrics(log)
    if s.opt.plot:
        from auv_hil.offline.compare import plot
        plot({s.opt.controller: log}, f"ArduSub SITL in the loop: {sc.name}", s.opt.plot)
    br = np.load(d_ / f"{bname}.npz")
    # the bridge's times count from its t0, which it sets again when it resumes commanding
    # (after a lost heartbeat, say); only the rows since the last resume are on the final t0
    t0v = bs.get("t0_vehicle_s") or 0.0
    back = np.flatnonzero(np.diff(br["t"]) < 0)
    first = int(back[-1]) + 1 if back.size else 0
    est, est_missing = estimator_error(rec["sitl_t"], rec["x"], br["t"][first:] + t0v,
                                       br["eta"][first:], float(np.nanmax(rec["sitl_t"])))
    if est_missing is not None and s.failsafe.get("bridge_ready_wall_s") is not None:
        est_missing += (f"; the new bridge took {s.failsafe['bridge_ready_wall_s']:.1f} s of "
                        "wall time to start")
    err = rec["x"][:, :3] - rec["ref"][:, :3]
    broach = broached_at(rec["x"], rec["ref"], ps["broach_z"]) is not None
    # diverged: more than DIVERGED_POS_M further from the target on some axis than it
    # started (a step of 3 m starts 3 m off)
    start_off = np.abs(err[0]) if len(err) and np.all(np.isfinite(err[0])) else np.zeros(3)
    diverged = bool(not np.all(np.isfinite(rec["x"]))
                    or (np.abs(err) - start_off).max() > DIVERGED_POS_M
                    or broach)
    relay = s.relay.counts
    arming = [(t, e) for t, e in s.relay.events if e in ("ARMED", "DISARMED")]
    texts = [(t, e) for t, e in s.relay.events if e not in ("ARMED", "DISARMED")][-30:]
    fw_events = [(round(t, 3), e) for t, e in sorted(arming + texts)]
    return {"transport": "udp", "clock": "lockstep (firmware frames)",
            "controller": s.opt.controller, "autopilot": "ardusub-sitl",
            "scenario": sc.name, "vehicle": sc.vehicle,
            **m, "estimator_error": est, "estimator_missing": est_missing,
            "broached": broach, "min_depth_m": float(np.nanmin(rec["x"][:, 2])),
            "surface_s": ps.get("surface_s", 0.0),
            "diverged": diverged, "duration_s": sc.duration_s, "speedup": s.opt.speedup,
            "navigation": s.navigation,
            "firmware_params": firmware_params(s.veh.thrusters.frame_config,
                                               s.opt.extra_params, s.nav_params),
            "real_time_factor": ps["real_time_factor"], "wall_s": ps["loop_wall_s"],
            "session_wall_s": wall, "released_at_vehicle_s": ps["released_at_s"],
            "state_msgs": bs["states_received"], "cmd_msgs": bs["cmds_sent"],
            "cmds_lost": 0, "deadline_misses": bs["deadline_misses"],
            "latency_ms": {"median": None, "p99": None},
            "manual_control_sysids": {str(k): v for k, v in
                                      relay["manual_control_sysids"].items()},
            "failsafe": s.failsafe, "firmware_events": fw_events,
            "gate": None if s.relay.gate is None else {"states": s.opt.gate_states,
                                                       **s.relay.gate.counts},
            "services": {"plant": ps, "bridge": bs, "relay": relay}}


def _mm(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def print_table(results: list[dict]) -> None:
    """Markdown table of firmware-in-the-loop results: the truth's final errors beside the
    estimator's (its depth error next to the truth's), the broach flag and why an estimator
    error is missing, if it is."""
    print("| controller | scenario | x / y / z RMSE mm | final pos. error mm | estimator pos. "
          "error mm | final / estimator depth mm | final / estimator psi mrad | broached | "
          "diverged | speed-up | wall s | states | cmds |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        rm, fe, ee = r["rmse"], r["final_error"], r["estimator_error"]
        fpos = max(fe["x_mm"], fe["y_mm"], fe["z_mm"])
        epos = None if ee["x_mm"] is None else max(ee["x_mm"], ee["y_mm"], ee["z_mm"])
        print(f"| {r['controller']} | {r['scenario']} (ardusub-sitl, {r['navigation']}) | "
              f"{rm['x_mm']:.2f} / "
              f"{rm['y_mm']:.2f} / {rm['z_mm']:.2f} | {fpos:.2f} | {_mm(epos)} | "
              f"{fe['z_mm']:.2f} / {_mm(ee['z_mm'])} | "
              f"{fe['psi_mrad']:.2f} / {_mm(ee['psi_mrad'])} | "
              f"{'yes' if r['broached'] else 'no'} | {'yes' if r['diverged'] else 'no'} | "
              f"{r['real_time_factor']:.1f} | {r['session_wall_s']:.1f} | {r['state_msgs']} | "
              f"{r['cmd_msgs']} |")
    for r in results:
        if r.get("estimator_missing"):
            print(f"{r['scenario']}: no estimator error: {r['estimator_missing']}")
        if r["broached"]:
            print(f"{r['scenario']}: BROACHED: the vehicle reached the surface (min depth "
                  f"{r['min_depth_m']:.2f} m) where no reference was")
