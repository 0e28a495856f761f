"""``auv-hil plant``, ``auv-hil bridge`` and ``auv-hil sitl``: the networked services."""

from __future__ import annotations

from auv_hil.service.flags import (
    add_impairment_args,
    add_service_args,
    clock_for,
    floats,
    impairment_from,
    manual_max_from,
    nonneg,
    positive,
    serve,
    start_service,
)
from auv_hil.service.progress import add_quiet_flag, wanted_by


def _plant(sub) -> None:
    p = sub.add_parser(
        "plant", help="run the simulated vehicle as a MAVLink service",
        description="Run the 6-DOF plant of a scenario behind a MAVLink 2 link: publishes "
        "HEARTBEAT (SUBMARINE) and ODOMETRY (LOCAL_NED / BODY_FRD) to its peer, applies the "
        "newest valid AUV_WRENCH with a zero-order hold, and falls back to the failsafe wrench "
        "when commands stop. Stats are written on exit (SIGINT/SIGTERM or end of scenario).")
    p.add_argument("--scenario", required=True, help="built-in scenario or TOML path")
    p.add_argument("--clock", choices=("lockstep", "realtime"),
                   help="default lockstep (realtime with --profile ardusub)")
    p.add_argument("--profile", choices=("auv-hil", "ardusub", "ardupilot-json"),
                   default="auv-hil",
                   help="ardusub: behave like an ArduSub flight controller (ATTITUDE + "
                   "LOCAL_POSITION_NED out, MANUAL_CONTROL in; real time). ardupilot-json: be "
                   "ArduPilot SITL's external physics (--model JSON): servo PWM in, IMU and "
                   "position out, lockstep on the firmware's frames; --listen its JSON port "
                   "(udp://127.0.0.1:9002)")
    p.add_argument("--release", choices=("thrust", "start", "never"), default="thrust",
                   help="ardupilot-json: hold the vehicle still at the scenario's start until a "
                   "thruster first runs (thrust, the default), not at all (start) or for good "
                   "(never: a bench test); the scenario's clock starts at the release")
    p.add_argument("--home-depth", type=nonneg, default=0.0, metavar="M",
                   help="ardupilot-json: the scenario's z = 0 is this far below the firmware's "
                   "home, the sea surface (default 0)")
    p.add_argument("--listen", required=True, metavar="URL",
                   help="udp://HOST:PORT or zenoh://HOST:PORT to serve the controller on")
    p.add_argument("--gcs", metavar="udp://HOST:PORT", help="also stream to a ground station")
    p.add_argument("--zenoh-connect", metavar="tcp/HOST:PORT",
                   help="join an existing Zenoh router instead of listening")
    p.add_argument("--tlog", metavar="FILE", help="record every frame both ways (tlog)")
    p.add_argument("--stats-json", metavar="FILE", help="write counters on exit")
    p.add_argument("--record", metavar="NPZ", help="write the true trajectory on exit")
    p.add_argument("--command-timeout", type=positive, default=0.5, metavar="S",
                   help="failsafe after this long without a valid command (default 0.5 s)")
    p.add_argument("--failsafe-wrench", type=floats(6, "--failsafe-wrench"),
                   default=[0.0] * 6, metavar="X,Y,Z,K,M,N",
                   help="wrench applied in failsafe (default zero: the buoyant hull rises)")
    p.add_argument("--max-wrench", type=floats(6, "--max-wrench"), metavar="X,Y,Z,K,M,N",
                   help="refuse commands beyond these magnitudes (default 2000 N, 1000 N m)")
    p.add_argument("--compute-delay-ms", type=nonneg, default=0.0,
                   help="lockstep: controller compute delay modelled in simulated time")
    p.add_argument("--no-wait", action="store_true",
                   help="realtime: start the clock at once instead of at the first command")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the vehicle")
    p.add_argument("--duration", type=positive, metavar="S",
                   help="run this long instead of the scenario's duration")
    p.add_argument("--ready-file", metavar="FILE",
                   help="realtime: write this file when the clock starts")
    add_service_args(p)
    p.set_defaults(func=_run_plant)


def _run_plant(args) -> int:
    from plant_sim.config import DEFAULT_MAX_WRENCH, PlantConfig
    from plant_sim.service import PlantService

    start_service(args)
    cfg = PlantConfig(scenario=args.scenario, listen=args.listen,
                      clock=clock_for(args, args.profile == "ardusub"), profile=args.profile,
                      manual_max_wrench=manual_max_from(args),
                      sysid=args.sysid, duration=args.duration, ready_file=args.ready_file,
                      gcs=args.gcs, tlog=args.tlog, stats_json=args.stats_json,
                      record=args.record, command_timeout=args.command_timeout,
                      failsafe_wrench=tuple(args.failsafe_wrench),
                      max_wrench=tuple(args.max_wrench or DEFAULT_MAX_WRENCH),
                      compute_delay_ms=args.compute_delay_ms,
                      wait_for_controller=not args.no_wait, zenoh_connect=args.zenoh_connect,
                      impairment=impairment_from(args), signing_key=args.signing_key,
                      insecure=args.insecure, busy_poll_us=args.busy_poll_us,
                      kernels=args.kernels, release=args.release,
                      home_depth=args.home_depth)
    if args.profile == "ardupilot-json":
        from plant_sim.json_physics import JsonPhysicsService
        return serve("plant", cfg, JsonPhysicsService, args)
    return serve("plant", cfg, PlantService, args)


def _bridge(sub) -> None:
    from auv_hil.controllers import PRESETS
    p = sub.add_parser(
        "bridge", help="run a controller as a MAVLink service",
        description="Receive the vehicle's ODOMETRY, run the controller (at each new state in "
        "lockstep, every Ts in real time on the newest state) and send AUV_WRENCH back. "
        "Stats are written on exit (SIGINT/SIGTERM).")
    p.add_argument("--controller", choices=sorted(PRESETS), required=True)
    p.add_argument("--connect", required=True, metavar="URL",
                   help="udp://HOST:PORT or zenoh://HOST:PORT of the vehicle")
    p.add_argument("--scenario", required=True,
                   help="scenario giving the vehicle model, Ts and the reference schedule")
    p.add_argument("--clock", choices=("lockstep", "realtime"),
                   help="default lockstep (realtime with --autopilot ardusub)")
    p.add_argument("--autopilot", choices=("auv-hil", "ardusub"), default="auv-hil",
                   help="ardusub: talk to an ArduSub flight controller as a GCS (sysid 255): "
                   "state from ATTITUDE + LOCAL_POSITION_NED, wrench as MANUAL_CONTROL")
    p.add_argument("--no-arm", action="store_true",
                   help="ardusub: do not set MANUAL and arm the vehicle once it has a position "
                   "(and do not disarm it on exit); wait until someone else does")
    p.add_argument("--local-origin", type=floats(3, "--local-origin"), default=[0.0] * 3,
                   metavar="X,Y,Z", help="ardusub: where the vehicle's EKF origin is in the "
                   "scenario's NED frame (m); added to LOCAL_POSITION_NED (default 0,0,0)")
    p.add_argument("--firmware-delay-ms", type=nonneg, default=12.0, metavar="MS",
                   help="ardusub firmware: its delay from MANUAL_CONTROL to the thrusters in "
                   "vehicle time, for the delay predictor (default 12, measured on SITL)")
    p.add_argument("--qp", choices=("daqp", "osqp"))
    p.add_argument("--target-system", type=int, default=1,
                   help="MAVLink system id of the vehicle to control")
    p.add_argument("--zenoh-connect", metavar="tcp/HOST:PORT")
    p.add_argument("--tlog", metavar="FILE")
    p.add_argument("--stats-json", metavar="FILE")
    p.add_argument("--record", metavar="NPZ",
                   help="write per step t, eta, nu (as received), tau (controller) and applied "
                   "(as the vehicle decodes it) on exit")
    p.add_argument("--gcs", metavar="udp://HOST:PORT",
                   help="operator's ground station: send it HEARTBEAT and POSITION_TARGET_LOCAL_"
                   "NED, take SET_POSITION_TARGET_LOCAL_NED from it (default: the schedule)")
    p.add_argument("--operator-envelope", type=floats(4, "--operator-envelope"),
                   metavar="X,Y,Z,YAW", help="refuse operator targets beyond |x|, |y|, |z| (m) "
                   "and |yaw| (rad); default 3,3,1,1.5708")
    p.add_argument("--inject-qp-failure", action="append", default=[],
                   type=floats(2, "--inject-qp-failure"), metavar="START,DURATION",
                   help="fault injection: every QP fails in this window of vehicle time (s)")
    p.add_argument("--inject-slow-step", action="append", default=[],
                   type=floats(3, "--inject-slow-step"), metavar="START,DURATION,MS",
                   help="fault injection: each step takes MS longer in this window (s)")
    p.add_argument("--ready-file", metavar="FILE",
                   help="write this file once warmed up with the link open (when READY=1 is "
                   "sent)")
    add_service_args(p)
    p.set_defaults(func=_run_bridge)


def _run_bridge(args) -> int:
    from bridge.service import BridgeConfig, BridgeService

    start_service(args)
    cfg = BridgeConfig(controller=args.controller, connect=args.connect,
                       target_system=args.target_system,
                       scenario=args.scenario, clock=clock_for(args, args.autopilot == "ardusub"),
                       autopilot=args.autopilot,
                       manual_max_wrench=manual_max_from(args),
                       stats_json=args.stats_json,
                       tlog=args.tlog, record=args.record, qp=args.qp,
                       zenoh_connect=args.zenoh_connect,
                       impairment=impairment_from(args),
                       inject_qp_failure=tuple(tuple(w) for w in args.inject_qp_failure),
                       inject_slow_step=tuple(tuple(w) for w in args.inject_slow_step),
                       signing_key=args.signing_key, insecure=args.insecure,
                       busy_poll_us=args.busy_poll_us, ready_file=args.ready_file,
                       kernels=args.kernels, gcs=args.gcs,
                       **({"operator_envelope": tuple(args.operator_envelope)}
                          if args.operator_envelope else {}),
                       manual_max_given=args.manual_max_wrench is not None,
                       arm=not args.no_arm, local_origin=tuple(args.local_origin),
                       firmware_delay_ms=args.firmware_delay_ms)
    return serve("bridge", cfg, BridgeService, args)


def _sitl(sub) -> None:
    from auv_hil.controllers import PRESETS
    p = sub.add_parser(
        "sitl", help="start plant and bridge on loopback and run a scenario end to end",
        description="Start 'auv-hil plant' and 'auv-hil bridge' as two processes on 127.0.0.1, "
        "run the scenario, and report RMSE, final error, real-time factor, message counts, "
        "lost commands, deadline misses and latency.")
    p.add_argument("--transport", choices=("udp", "zenoh"), default="udp")
    p.add_argument("--clock", choices=("lockstep", "realtime"),
                   help="default lockstep (realtime with --autopilot ardusub)")
    p.add_argument("--autopilot", choices=("auv-hil", "ardusub"), default="auv-hil",
                   help="ardusub: the plant plays an ArduSub (--profile ardusub), the bridge "
                   "its GCS (MANUAL_CONTROL)")
    p.add_argument("--controller", choices=sorted(PRESETS), default="mpc1")
    p.add_argument("--scenario", default="max-current")
    p.add_argument("--compute-delay-ms", type=nonneg, default=0.0)
    p.add_argument("--no-pin", action="store_true",
                   help="lockstep: do not put plant and bridge on one CPU (by default they share "
                   "one: the frames alternate, so the CPU never idles between them)")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--tlog", metavar="FILE", help="plant-side tlog of both directions")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--signing-key", metavar="FILE", help="sign the link both ways with this key")
    p.add_argument("--busy-poll-us", type=nonneg, default=0.0, metavar="US",
                   help="both services poll without sleeping for up to US per wait, each on a "
                   "CPU of its own (default 0: sleep)")
    p.add_argument("--ardusub-sitl", metavar="PATH",
                   help="with --autopilot ardusub: fly ArduSub's own SITL firmware (built with "
                   "./waf configure --board sitl && ./waf sub), the plant as its JSON physics "
                   "(default: $AUV_HIL_ARDUSUB_SITL; neither: our fake ArduSub profile)")
    p.add_argument("--speedup", type=positive, metavar="N",
                   help="with --ardusub-sitl: the firmware's --speedup (default 5)")
    p.add_argument("--ardusub-param", action="append", default=[], type=_param_arg,
                   metavar="NAME=VALUE", help="with --ardusub-sitl: a firmware parameter for its "
                   "defaults file (repeatable; wins over ours, e.g. INS_GYRO_FILTER=20)")
    add_impairment_args(p)
    add_quiet_flag(p)
    p.set_defaults(func=_run_sitl)


def _param_arg(text: str) -> tuple[str, float]:
    import argparse
    import math
    name, _, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not name or not name.replace("_", "").isalnum() or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"--ardusub-param must be NAME=NUMBER, got {text!r}")
    return name.upper(), v


def _run_sitl(args) -> int:
    from auv_hil.harness import ardusub_firmware, ardusub_sitl
    from auv_hil.harness.sitl import SitlOptions, print_table, run_sitl
    from auv_hil.service.runtime import write_json
    fw = ardusub_firmware.firmware_path(args.ardusub_sitl) if args.autopilot == "ardusub" else None
    if fw:
        res = run_sitl(SitlOptions(autopilot="ardusub", ardusub_sitl=fw, speedup=args.speedup,
                                   controller=args.controller, scenario=args.scenario,
                                   tlog=args.tlog, plot=args.plot,
                                   ardusub_params=dict(args.ardusub_param),
                                   progress=wanted_by(args)))
        ardusub_sitl.print_table([res])
        if args.json:
            write_json(args.json, res)
        return 0
    res = run_sitl(SitlOptions(transport=args.transport,
                               clock=clock_for(args, args.autopilot == "ardusub"),
                               autopilot=args.autopilot, pin=not args.no_pin,
                               controller=args.controller, scenario=args.scenario,
                               compute_delay_ms=args.compute_delay_ms, tlog=args.tlog,
                               plot=args.plot, impairment=impairment_from(args),
                               signing_key=args.signing_key, busy_poll_us=args.busy_poll_us))
    print_table([res])
    if args.json:
        write_json(args.json, res)
    return 0


def _bench(sub) -> None:
    p = sub.add_parser(
        "bench", help="measure controller, QP, plant and SITL timing on this machine",
        description="Benchmarks with BLAS pinned to one thread: controller step times over "
        "max-current (MPC1 broken down), QP backends with accuracy, plant physics step, "
        "lockstep SITL wall time over UDP and Zenoh against the in-process run and real-time "
        "loopback latency, each sleeping and with busy-poll; service import time and memory; "
        "the docking loop under a 20 000/s flood, unsigned and signed.")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--no-sitl", action="store_true", help="skip the networked runs")
    p.add_argument("--no-flood", action="store_true", help="skip the flooded docking runs")
    add_quiet_flag(p)
    p.set_defaults(func=_run_bench)


def _run_bench(args) -> int:
    from auv_hil.harness.bench import print_report, run_bench
    from auv_hil.service.runtime import write_json
    res = run_bench(with_sitl=not args.no_sitl, with_flood=not args.no_flood,
                    progress=wanted_by(args))
    if args.json:   # first: a report that fails to print loses no measurement
        write_json(args.json, res)
    print_report(res)
    return 0


def _fuzz(sub) -> None:
    p = sub.add_parser(
        "fuzz", help="throw hostile datagrams at a running plant and a running bridge",
        description="Start a plant and a bridge on loopback and send each N seeded hostile "
        "datagrams (random bytes, truncation, bit flips, bad CRC and length, unknown ids, "
        "NaN/inf fields, out-of-range wrenches and states, wrong targets, replays); report "
        "their counters and check that neither stopped or emitted a non-finite value.")
    p.add_argument("--cases", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", choices=("auv-hil", "ardusub"), default="auv-hil",
                   help="ardusub: MANUAL_CONTROL to a plant --profile ardusub and ArduSub "
                   "telemetry to a bridge --autopilot ardusub (both real time)")
    p.add_argument("--json", metavar="FILE")
    add_quiet_flag(p)
    p.set_defaults(func=_run_fuzz)


def _run_fuzz(args) -> int:
    from auv_hil.harness.fuzz import run_fuzz
    from auv_hil.service.runtime import write_json
    r = run_fuzz(args.cases, args.seed, args.profile, progress=wanted_by(args))
    p, b = r["plant"], r["bridge"]
    ps, bs = p["stats"], b["stats"]
    print(f"plant : {args.cases} cases in {r['plant_wall_s']:.1f} s, alive {p['alive_during']}, "
          f"exit {p['exit_code']}; malformed {ps['frames_malformed']}, rejected invalid "
          f"{ps['cmds_rejected_invalid']} (wrong target {ps['cmds_wrong_target']}), accepted "
          f"{ps['cmds_accepted']}, duplicates {ps['cmds_duplicate']}, gaps "
          f"{ps['frames_gap']}; applied wrenches finite {p['applied_finite']}")
    print(f"bridge: {args.cases} cases in {r['bridge_wall_s']:.1f} s, alive {b['alive_during']}, "
          f"exit {b['exit_code']}; malformed {bs['frames_malformed']}, states rejected "
          f"{bs['state_rejected_invalid']}, stale {bs['states_stale']}, duplicate "
          f"{bs['states_duplicate']}, plant resets {bs['plant_resets']}, fallbacks "
          f"{bs['fallbacks']}; wrenches seen {b['wrenches_seen']}, non-finite "
          f"{b['wrenches_nonfinite']}")
    print("cases per kind (plant):", p["cases"])
    print("malformed by kind: plant", ps["frames_malformed_by_kind"], "bridge",
          bs["frames_malformed_by_kind"])
    if args.json:
        write_json(args.json, r)
    ok = (p["alive_during"] and b["alive_during"] and p["exit_code"] == 0
          and b["exit_code"] == 0 and p["applied_finite"] and b["wrenches_nonfinite"] == 0)
    return 0 if ok else 1


def _router(sub) -> None:
    p = sub.add_parser(
        "zenoh-router", help="run a Zenoh router (the rendezvous of a multi-host deployment)",
        description="Run Eclipse Zenoh in router mode on the given endpoint until SIGINT/SIGTERM; "
        "plants and bridges join it with --zenoh-connect.")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="tcp/HOST:PORT")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback endpoint (the router does not check signatures)")
    p.set_defaults(func=_run_router)


def _run_router(args) -> int:
    from auv_hil.link.transport.base import check_exposure
    from auv_hil.link.transport.zenoh_link import run_router
    from auv_hil.service.runtime import StopFlag
    check_exposure([args.listen], False, args.insecure, "zenoh-router")
    run_router(args.listen, StopFlag().install())
    return 0


def _soak(sub) -> None:
    p = sub.add_parser(
        "soak", help="N vehicle/controller pairs as clients of one Zenoh router, real time",
        description="Start a Zenoh router and N plant/bridge pairs on loopback, run them in real "
        "time (optionally killing and restarting the router mid-run) and report per pair the "
        "commands sent/received/lost, latency p50/p99, deadline misses and memory.")
    p.add_argument("--pairs", type=int, default=8)
    p.add_argument("--duration", type=positive, default=300.0, metavar="S")
    p.add_argument("--router-restart-at", type=positive, metavar="S")
    p.add_argument("--find-max", action="store_true",
                   help="ramp the number of pairs (2, 4, 6, ...) until a run has a deadline "
                   "miss, a lost command or a failsafe; report the largest healthy count and "
                   "what ran out first (CPU, memory or the router)")
    p.add_argument("--json", metavar="FILE")
    add_quiet_flag(p)
    p.set_defaults(func=_run_soak)


def _run_soak(args) -> int:
    from auv_hil.harness.soak import find_max_pairs, memory_growth, run_soak
    from auv_hil.service.runtime import write_json
    if args.find_max:
        m = find_max_pairs(args.duration, progress=wanted_by(args))
        print("| pairs | healthy | deadline misses | lost | failsafes | services CPU | "
              "router core | services RSS MiB | RAM free min MiB |")
        print("|---|---|---|---|---|---|---|---|---|")
        for q in m["runs"]:
            ld = q.get("load")
            if ld is None:
                print(f"| {q['pairs']} | no: {q['error']} | | | | | | | |")
                continue
            print(f"| {q['pairs']} | {'yes' if q['healthy'] else 'no'} | "
                  f"{q['deadline_misses']} | {q['cmds_lost']} | {q['failsafes']} | "
                  f"{ld['services_cpu_share']:.0%} | {ld['router_core_share']:.0%} | "
                  f"{ld['services_rss_mib']:.0f} | {ld['mem_available_min_mib']:.0f} |")
        print(f"largest healthy fleet: {m['max_healthy_pairs']} pairs; first limit: "
              f"{m['limited_by']}")
        if args.json:
            write_json(args.json, m)
        return 0
    r = run_soak(args.pairs, args.duration, args.router_restart_at, progress=wanted_by(args))
    print("| sysid | sent | received | lost | latency p50 / p99 ms | deadline misses | "
          "failsafes | plant RSS MiB start/end | bridge RSS MiB start/end |")
    print("|---|---|---|---|---|---|---|---|---|")
    for q in r["per_pair"]:
        lat, m = q["latency_ms"], q["rss_kib"]
        print(f"| {q['sysid']} | {q['cmds_sent']} | {q['cmds_received']} | {q['cmds_lost']} | "
              f"{lat['median']:.2f} / {lat['p99']:.2f} | {q['deadline_misses']} | "
              f"{q['failsafe_events']} | {m['plant'][0] / 1024:.0f} / {m['plant'][1] / 1024:.0f}"
              f" | {m['bridge'][0] / 1024:.0f} / {m['bridge'][1] / 1024:.0f} |")
    print(f"largest memory growth: {memory_growth(r):.1%}")
    if args.json:
        write_json(args.json, r)
    return 0


def _flood(sub) -> None:
    from auv_hil.controllers import PRESETS
    p = sub.add_parser(
        "flood", help="a real-time docking run with both services flooded by garbage",
        description="Run a real-time plant and bridge on loopback through a relay that adds, "
        "towards each, RATE datagrams/s of random bytes behind a MAVLink 2 magic byte and "
        "well-formed frames for another system; report whether the vehicle still docks.")
    p.add_argument("--rate", type=positive, default=20000.0, metavar="N",
                   help="hostile datagrams per second towards each service (default 20000)")
    p.add_argument("--controller", choices=sorted(PRESETS), default="mpc1-robust")
    p.add_argument("--scenario", default="max-current")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--signing-key", metavar="FILE", help="both services sign and verify")
    p.add_argument("--json", metavar="FILE")
    p.set_defaults(func=_run_flood)


def _run_flood(args) -> int:
    from auv_hil.harness.flood import FloodOptions, run_flood
    from auv_hil.service.runtime import write_json
    r = run_flood(FloodOptions(args.rate, args.controller, args.scenario, args.seed,
                               args.signing_key))
    print(flood_line(r))
    if args.json:
        write_json(args.json, r)
    return 0


def flood_line(r: dict) -> str:
    """One line of a flood run's outcome."""
    fe, ps, bs = r["final_error"], r["services"]["plant"], r["services"]["bridge"]
    return (f"flood {r['relay']['flood_rate_each']:.0f}/s each{' signed' if r['signed'] else ''}"
            f": final error {max(fe['x_mm'], fe['y_mm'], fe['z_mm']):.2f} mm, RTF "
            f"{r['real_time_factor']:.3f}, failsafes {r['failsafe_events']}, state timeouts "
            f"{r['state_timeouts']}, cmds accepted {ps['cmds_accepted']}, plant refused "
            f"{ps['frames_malformed']} malformed + {ps['cmds_wrong_target']} wrong target "
            f"(peak {ps['refused_per_s_peak']:.0f}/s), bridge refused {bs['frames_malformed']} "
            f"malformed + {bs['frames_wrong_source']} wrong source")


def _warm_cache(sub) -> None:
    p = sub.add_parser(
        "warm-cache", help="compile every kernel a service uses into the cache (at install)",
        description="Load or compile the plant's, the predictor's and every controller "
        "preset's compiled kernels, so that a service's first start loads them instead of "
        "compiling for many seconds. Run by 'make install' and 'make install-systemd' (there "
        "with NUMBA_CACHE_DIR set to each unit's CacheDirectory).")
    add_quiet_flag(p)
    p.set_defaults(func=_run_warm_cache)


def _run_warm_cache(args) -> int:
    from auv_hil.harness.warm import warm_cache
    r = warm_cache(progress=wanted_by(args))
    total = sum(r["seconds"].values())
    print(f"compiled-kernel cache warm in {r['cache_dir']}: {total:.1f} s "
          + ", ".join(f"{k} {v:.1f} s" for k, v in r["seconds"].items()))
    return 0


REGISTRY = [_plant, _bridge, _sitl, _bench, _fuzz, _flood, _router, _soak, _warm_cache]
