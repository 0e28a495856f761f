"""Offline comparison of controllers on one scenario (``auv-hil compare``): JSON, table, plot.

A run that diverges (``auv_hil.offline.metrics``: roll-over, broached, runaway, numerical) is
reported in its entry, never raised: the comparison always finishes."""

from __future__ import annotations

import numpy as np

from auv_hil.controllers import make_controller
from auv_hil.model.dynamics import Model
from auv_hil.model.scenario import Scenario, load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.offline.closed_loop import AXES, RunLog, metrics, run_closed_loop
from auv_hil.offline.paper import paper_rmse
from auv_hil.sim.plant import Plant


def run_one(sc: Scenario, model: Model, name: str, qp: str | None = None,
            seed: int | None = None, give_velocity: bool = False) -> tuple[dict, RunLog]:
    """One controller on one scenario: the JSON entry of ``compare`` and the log
    (``give_velocity``: the scenario's target velocity handed to a following controller)."""
    ctrl = make_controller(name, model, sc.Ts, qp=qp)
    # load the compiled kernels first, so wall_s is the run itself (as the services do)
    ctrl.step(0.0, sc.eta0, sc.nu0, sc.eta_ref(0.0))
    Plant.for_scenario(sc, model).step(np.zeros(6))
    log = run_closed_loop(sc, model, ctrl, seed, give_velocity=give_velocity)   # resets it
    entry = metrics(log)
    entry["step_us"] = {"median": float(np.median(log.step_us)),
                        "p99": float(np.percentile(log.step_us, 99))}
    entry["qp_failures"] = int(log.qp_failures)
    entry["saturated_s"] = float(log.saturated_steps * sc.Ts)
    entry["wall_s"] = float(log.wall_s)
    return entry, log


def compare(scenario: str, controllers: list[str], qp: str | None = None,
            seed: int | None = None, record: str | None = None,
            give_velocity: bool = False) -> tuple[dict, dict[str, RunLog]]:
    """Run each controller in-process against the plant; returns (report dict, logs).

    ``record``: a path prefix; each controller's run is written as ``<record><name>.npz`` as
    soon as it ends, with the plant's ``--record`` keys: ``t`` (s), ``x`` (the true state, eta
    then nu; NED m, rad; body m/s, rad/s), ``ref`` (the target as given, not the plan) and
    ``tau`` (N, N m)."""
    sc = load_scenario(scenario)
    model = Model.from_vehicle(load_vehicle(sc.vehicle))
    out = {"scenario": sc.name, "vehicle": sc.vehicle, "Ts": sc.Ts, "duration_s": sc.duration_s,
           "seed": sc.seed if seed is None else seed, "controllers": {}}
    logs = {}
    for name in controllers:
        out["controllers"][name], logs[name] = run_one(sc, model, name, qp, seed, give_velocity)
        if record is not None:
            log = logs[name]
            np.savez(f"{record}{name}.npz", t=log.t, x=log.x, ref=log.ref, tau=log.tau)
    return out, logs


def markdown_table(report: dict) -> str:
    """RMSE per output, ours beside the paper's Table 2 where it has the row."""
    names = list(report["controllers"])
    head = "| output | " + " | ".join(
        f"{n} ours | {n} paper" for n in names) + " |"
    sep = "|---|" + "---|---|" * len(names)
    lines = [f"RMSE, scenario `{report['scenario']}` (seed {report['seed']})", "", head, sep]
    for ax in AXES:
        cells = []
        for n in names:
            ours = report["controllers"][n]["rmse"][ax]
            ref = paper_rmse(n, report["scenario"])
            cells += [f"{ours:.1f}", "-" if ref is None else f"{ref[ax]:g}"]
        label = ax.replace("_mm", " / mm").replace("_mrad", " / mrad")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| controller | final x/y/z mm | final phi/theta/psi mrad | peak roll/pitch mrad "
              "| diverged | step us median/p99 | QP failures | wall s |",
              "|---|---|---|---|---|---|---|---|"]
    for n in names:
        c = report["controllers"][n]
        fe, pa = c["final_error"], c["peak_attitude"]
        div = (f"{c['divergence_reason']} at {c['diverged_at_s']:.1f} s" if c["diverged"]
               else "no")
        lines.append(f"| {n} | {fe['x_mm']:.2f} / {fe['y_mm']:.2f} / {fe['z_mm']:.2f} | "
                     f"{fe['phi_mrad']:.2f} / {fe['theta_mrad']:.2f} / {fe['psi_mrad']:.2f} | "
                     f"{1e3 * pa['roll_rad']:.1f} / {1e3 * pa['pitch_rad']:.1f} | {div} | "
                     f"{c['step_us']['median']:.0f} / {c['step_us']['p99']:.0f} | "
                     f"{c['qp_failures']} | {c['wall_s']:.2f} |")
    return "\n".join(lines)


def plot(logs: dict[str, RunLog], title: str, path: str) -> None:
    """Outputs (reference dashed) and wrenches per controller, like the paper's Figs. 2-3."""
    from auv_hil.offline.figures import pyplot, save
    plt = pyplot()

    n = len(logs)
    fig, axes = plt.subplots(n, 2, figsize=(12, 3.2 * n), squeeze=False)
    labels = ["x", "y", "z", "phi", "theta", "psi"]
    wl = ["X", "Y", "Z", "K", "M", "N"]
    for row, (name, log) in enumerate(logs.items()):
        ax = axes[row][0]
        for i in range(6):
            line, = ax.plot(log.t, log.x[:, i], label=labels[i])
            ax.plot(log.t, log.ref[:, i], "--", color=line.get_color(), linewidth=0.8)
        ax.set_title(f"{name}: outputs (m, rad), reference dashed")
        ax.set_xlabel("t / s")
        ax.legend(ncol=6, fontsize=7)
        ax = axes[row][1]
        for i in range(6):
            ax.plot(log.t[:-1], log.tau[:, i], label=wl[i])
        ax.set_title(f"{name}: wrench (N, N m)")
        ax.set_xlabel("t / s")
        ax.legend(ncol=6, fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)
