"""Subcommand registrations for ``auv-hil`` (each adds its parser and its handler)."""

from __future__ import annotations

import argparse

from auv_hil.controllers import PRESETS
from auv_hil.errors import ConfigError
from auv_hil.link.wire.ardusub import GUIDED_CONTROLLER
from auv_hil.service.flags import floats, positive
from auv_hil.service.progress import add_quiet_flag, wanted_by
from auv_hil.service.runtime import write_json


def _simulate(sub) -> None:
    p = sub.add_parser(
        "simulate", help="run the plant open loop under a constant wrench, write the true state",
        description="Integrate the 6-DOF vehicle (RK4 at the scenario's physics rate) under the "
        "scenario's current with a constant body-frame wrench and write the true state as CSV "
        "(t,x,y,z,phi,theta,psi,u,v,w,p,q,r; NED m and rad, body m/s and rad/s).")
    p.add_argument("--scenario", default="no-current",
                   help="built-in scenario name or TOML path (current, physics rate, initial "
                   "state); default no-current")
    p.add_argument("--vehicle", help="built-in vehicle name or TOML path; default: the "
                   "scenario's vehicle")
    p.add_argument("--wrench", type=floats(6, "--wrench"), default=[0.0] * 6,
                   metavar="X,Y,Z,K,M,N", help="body-frame wrench in N and N m; default zero")
    p.add_argument("--duration", type=positive, metavar="S",
                   help="simulated seconds; default: the scenario's duration")
    p.add_argument("--out", required=True, metavar="CSV", help="output file for the true state")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from auv_hil.offline.simulate import simulate_open_loop, write_csv
    rows = simulate_open_loop(args.scenario, args.wrench, args.duration, args.vehicle)
    write_csv(args.out, rows)
    t, *x = rows[-1]
    print(f"wrote {len(rows)} rows to {args.out}; final t = {t:.2f} s, "
          f"eta = [{', '.join(f'{v:.4f}' for v in x[:6])}], "
          f"nu = [{', '.join(f'{v:.4f}' for v in x[6:])}]")
    return 0


def _controller_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in PRESETS and n != GUIDED_CONTROLLER]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"unknown controller {bad[0] if bad else text!r}; choose from "
            f"{', '.join((*PRESETS, GUIDED_CONTROLLER))}")
    return names


def _compare(sub) -> None:
    p = sub.add_parser(
        "compare", help="run controllers in-process against the plant and compare with Table 2",
        description="Run each controller in the loop with the plant (physics at its rate, INS "
        "noise seeded), print a markdown RMSE table beside the paper's Table 2, and optionally "
        "write the JSON report and a plot of outputs and wrenches.")
    p.add_argument("--scenario", required=True, help="built-in scenario name or TOML path")
    p.add_argument("--controllers", type=_controller_list, default=["mpc1", "mpc2", "mpc3"],
                   help="comma-separated presets; default mpc1,mpc2,mpc3")
    p.add_argument("--qp", choices=("daqp", "osqp"), help="QP backend (default: daqp)")
    p.add_argument("--seed", type=int, help="INS noise seed (default: the scenario's)")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--plot", metavar="PNG", help="write outputs and wrenches per controller")
    p.add_argument("--record", metavar="PREFIX", help="write each controller's run as "
                   "PREFIX<controller>.npz (t, x, ref, tau: the plant's --record keys)")
    p.add_argument("--target-velocity", action="store_true", help="hand the scenario's target "
                   "velocity ([[motion]]) to the controllers that follow targets, as an "
                   "operator's velocity fields would (default: estimated from the poses)")
    p.set_defaults(func=_run_compare)


def _run_compare(args: argparse.Namespace) -> int:
    from auv_hil.offline.compare import compare, markdown_table, plot
    report, logs = compare(args.scenario, args.controllers, args.qp, args.seed, args.record,
                           args.target_velocity)
    print(markdown_table(report))
    if args.json:
        write_json(args.json, report)
    if args.plot:
        plot(logs, f"{report['scenario']} ({report['vehicle']})", args.plot)
    return 0


def _demo(sub) -> None:
    p = sub.add_parser(
        "demo", help="the SITL docking demo (what 'make sitl' runs)",
        description="Run the lockstep SITL over UDP on loopback -- plant and bridge as two "
        "processes -- for MPC1 and MPC2 under the max-current scenario, and print their table "
        "beside the in-process reference.")
    p.add_argument("--scenario", default="max-current")
    p.add_argument("--controllers", type=_controller_list, default=["mpc1", "mpc2"])
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from auv_hil.harness.sitl import SitlOptions, print_table, run_sitl
    from auv_hil.offline.compare import compare
    results = [run_sitl(SitlOptions(transport="udp", clock="lockstep", controller=c,
                                    scenario=args.scenario)) for c in args.controllers]
    print(f"Lockstep SITL over UDP, scenario {args.scenario}:\n")
    print_table(results)
    ref = compare(args.scenario, args.controllers)[0]["controllers"]
    print("\nSame seed in-process (auv-hil compare): "
          + "; ".join(f"{c} x/y/z RMSE {ref[c]['rmse']['x_mm']:.2f} / "
                      f"{ref[c]['rmse']['y_mm']:.2f} / {ref[c]['rmse']['z_mm']:.2f} mm"
                      for c in args.controllers))
    same = all(abs(r["rmse"][k] - ref[r["controller"]]["rmse"][k])
               <= 1e-6 * abs(ref[r["controller"]]["rmse"][k]) for r in results for k in r["rmse"])
    print("lockstep reproduces the in-process run: " + ("yes" if same else "NO"))
    return 0 if same else 1


def _campaign(sub) -> None:
    p = sub.add_parser(
        "campaign", help="grids / Monte Carlo sets of offline runs, in parallel",
        description="Run every controller on every scenario over seeds and a grid of varied "
        "quantities (noise, V_c, beta_c, d_c, added_mass, damping, mismatch, ref_x, ref_y, "
        "ref_z, ref_psi), or over a seeded quasi-random sample of the docking envelope "
        "(--envelope N: targets x, y in [-10, 10] m, z in [-2, 2] m, psi in [-pi, pi] from "
        "rest at any heading; currents V_c in [0, 0.8] m/s, beta_c in [0, pi/4] rad/s, d_c in "
        "[0, 0.2] m/s; each run as long as its approach needs), "
        "on the local cores or an existing Dask cluster. Writes per-run results (wrapped "
        "errors, peak error and attitude, time to within 5 cm and 5 mrad, divergence and its "
        "reason) and summaries: per grid point (median and p95 of RMSE and final error, "
        "divergence rate, and each controller's noise margin when noise is varied) or the "
        "envelope table per scenario and controller. A diverging run is reported, never "
        "raised. --tracking N instead follows N moving docks (lines, circles with the heading "
        "on the tangent, heave) at both INS levels, with the dock's velocity given and from "
        "its poses alone, and prints the tracking table (auv_hil/offline/tracking.py).")
    p.add_argument("--scenario", type=_scenario_list,
                   help="built-in scenario name or TOML path; several comma-separated (e.g. "
                   "max-current,max-current-realistic-ins for both INS levels)")
    p.add_argument("--controllers", type=_controller_list, default=["mpc1"])
    p.add_argument("--seeds", type=int, help="runs (INS seeds) per grid point or sample "
                   "point; default 5, or 1 with --envelope")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=a:b:n",
                   help="vary KEY over n values from a to b (repeatable: a grid)")
    p.add_argument("--envelope", type=int, metavar="N",
                   help="sample N points of the docking envelope (seeded; 256 is a power of "
                   "two, which Sobol' sampling prefers)")
    p.add_argument("--sampler", choices=("sobol", "lhs"), default="sobol",
                   help="envelope sampler (scipy.stats.qmc): scrambled Sobol' (default) or "
                   "Latin hypercube")
    p.add_argument("--envelope-seed", type=int, default=0, metavar="SEED",
                   help="seed of the envelope sample (default 0)")
    p.add_argument("--autopilot", choices=("auv-hil", "ardusub"), default="auv-hil",
                   help="ardusub (with --ardusub-sitl or $AUV_HIL_ARDUSUB_SITL): the BlueROV2 "
                   "envelope through ArduSub's own firmware, --envelope N cases (x, y +-3 m, "
                   "z +-1 m never above 0.5 m depth, any heading, initial depth 0.5-5 m, "
                   "currents <= 0.3 m/s) for each controller (ardusub-guided too) and "
                   "--navigation set-up (auv_hil/harness/ardusub_campaign.py)")
    p.add_argument("--ardusub-sitl", metavar="PATH",
                   help="with --autopilot ardusub: the firmware (default $AUV_HIL_ARDUSUB_SITL)")
    p.add_argument("-I", "--instances", type=int, default=2, metavar="N",
                   help="with --autopilot ardusub: N firmware instances at once (ports 9002 + "
                   "10 I, I = 1..N; default 2)")
    p.add_argument("--navigation", type=_scenario_list, default=["gps", "dvl"],
                   help="with --autopilot ardusub: the navigation set-ups, comma-separated "
                   "(default gps,dvl)")
    p.add_argument("--speedup", type=positive, metavar="N",
                   help="with --autopilot ardusub: the firmware's --speedup (default 5); each "
                   "run is appended to JSON.runs.jsonl as it ends, and a campaign started "
                   "again with the same cases runs only what that file lacks")
    p.add_argument("--tracking", type=int, metavar="N",
                   help="the tracking campaign: N moving docks (--scenario not needed)")
    p.add_argument("--tracking-seed", type=int, default=0, metavar="SEED",
                   help="seed of the tracking sample (default 0)")
    p.add_argument("--duration", type=positive, metavar="S",
                   help="run length in s (default: the scenario's; with --envelope the "
                   "step, the planned approach and 25 s to settle)")
    p.add_argument("--workers", type=int, help="local processes (default: all cores)")
    p.add_argument("--dask-scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing Dask distributed cluster instead")
    p.add_argument("--json", metavar="FILE", required=True)
    p.add_argument("--summary-json", metavar="FILE",
                   help="also write the report without its per-run list (small enough to keep)")
    p.add_argument("--plot", metavar="PNG", help="with --vary: RMSE and divergence rate "
                   "against the first varied key; with --envelope: the divergence map")
    add_quiet_flag(p)
    p.set_defaults(func=_run_campaign)


def _scenario_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give at least one scenario")
    return names


def _run_campaign(args: argparse.Namespace) -> int:
    from auv_hil.offline import envelope as env
    from auv_hil.offline.campaign import campaign, parse_vary, plot
    from auv_hil.service.runtime import write_json
    if args.tracking is not None:
        from auv_hil.offline import tracking as tr
        rep = tr.tracking(args.tracking, args.controllers, args.tracking_seed, args.workers)
        write_json(args.json, rep)
        if args.summary_json:
            write_json(args.summary_json, {k: v for k, v in rep.items() if k != "runs"})
        print(tr.table(rep["tracking_summary"]))
        return 0
    if args.autopilot == "ardusub":
        return _run_firmware_campaign(args)
    if GUIDED_CONTROLLER in args.controllers:
        raise ConfigError(f"campaign: {GUIDED_CONTROLLER} is ArduSub's own controller: it "
                          "needs --autopilot ardusub")
    if not args.scenario:
        raise ConfigError("campaign: give --scenario (or --tracking N)")
    vary = [parse_vary(v) for v in args.vary]
    envelope = None
    if args.envelope is not None:
        envelope = {"n": args.envelope, "seed": args.envelope_seed, "sampler": args.sampler}
    seeds = args.seeds if args.seeds is not None else (1 if envelope else 5)
    rep = campaign(args.scenario, args.controllers, seeds, vary, args.workers,
                   args.dask_scheduler, envelope, args.duration, progress=wanted_by(args))
    write_json(args.json, rep)
    if args.summary_json:
        write_json(args.summary_json, {k: v for k, v in rep.items() if k != "runs"})
    for s in rep.get("summary", []):
        fe = s["final_error"]
        worst = max((fe[a]["median"] or 0.0) for a in ("x_mm", "y_mm", "z_mm")) if fe else 0.0
        where = f"{s['scenario']} " if len(rep["scenarios"]) > 1 else ""
        print(f"{s['controller']:>12} {where}{s['params']}: diverged {s['divergence_rate']:.0%}, "
              f"median final position error {worst:.2f} mm")
    if "noise_margin" in rep:
        print("noise margin (largest factor with >= 95 % of seeds stable):",
              rep["noise_margin"])
    if envelope:
        print(env.table(rep["envelope_summary"]))
    if args.plot:
        if envelope:
            env.divergence_map(rep, args.plot)
        else:
            plot(rep, args.plot)
    return 0


def _run_firmware_campaign(args: argparse.Namespace) -> int:
    import sys

    from auv_hil.harness import ardusub_campaign as fc
    from auv_hil.harness.ardusub_firmware import check_firmware, firmware_path
    from auv_hil.model.navigation import MODES
    from auv_hil.service.runtime import write_json
    fw = firmware_path(args.ardusub_sitl)
    if not fw:
        raise ConfigError("campaign --autopilot ardusub: give --ardusub-sitl PATH or set "
                          "$AUV_HIL_ARDUSUB_SITL")
    check_firmware(fw)
    if args.envelope is None:
        raise ConfigError("campaign --autopilot ardusub: give --envelope N (cases)")
    bad = [n for n in args.navigation if n not in MODES]
    if bad:
        raise ConfigError(f"--navigation {bad[0]!r}: choose from {', '.join(MODES)}")
    scenario = (args.scenario or ["bluerov2-docking"])[0]
    total = args.envelope * len(args.controllers) * len(args.navigation)
    done = [0]

    def progress(row: dict) -> None:
        done[0] += 1
        if not args.quiet:
            print(f"[{done[0]}/{total}] case {row['case']} {row['controller']} "
                  f"{row['navigation']}: RMSE {row['rmse_pos_mm']} mm, final "
                  f"{row['final_pos_mm']} mm, diverged {row['diverged']}, broached "
                  f"{row['broached']}{' (' + row['error'] + ')' if row['error'] else ''}",
                  file=sys.stderr, flush=True)

    rep = fc.run_campaign(fw, scenario, args.controllers, args.navigation, args.envelope,
                          args.envelope_seed, args.instances, args.speedup, progress,
                          runs_file=args.json + ".runs.jsonl")
    write_json(args.json, rep)
    if args.summary_json:
        write_json(args.summary_json, {k: v for k, v in rep.items() if k != "runs"})
    print(fc.table(rep))
    return 0


REGISTRY = [_simulate, _compare, _demo, _campaign]
