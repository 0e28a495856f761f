"""``auv-hil plant``, ``auv-hil bridge`` and ``auv-hil sitl``: the networked services."""

from __future__ import annotations

import argparse
import math

from auv_hil.controllers import PRESETS
from auv_hil.link.transport.base import check_exposure
from auv_hil.link.transport.zenoh_link import run_router
from auv_hil.link.wire.ardusub import GUIDED_CONTROLLER
from auv_hil.model.navigation import MODES
from auv_hil.service.clocks import clock_for
from auv_hil.service.flags import (
    add_impairment_args,
    add_service_args,
    impairment_from,
    nonneg,
    positive,
    serve,
    start_service,
)
from auv_hil.service.options import from_args
from auv_hil.service.progress import add_quiet_flag, wanted_by
from auv_hil.service.runtime import StopFlag, write_json
from bridge.config import BridgeConfig
from plant_sim.config import PlantConfig


def _plant(sub) -> None:
    p = sub.add_parser(
        "plant", help="run the simulated vehicle as a MAVLink service",
        description="Run the 6-DOF plant of a scenario behind a MAVLink 2 link: publishes "
        "HEARTBEAT (SUBMARINE) and ODOMETRY (LOCAL_NED / BODY_FRD) to its peer, applies the "
        "newest valid AUV_WRENCH with a zero-order hold, and falls back to the failsafe wrench "
        "when commands stop. Stats are written on exit (SIGINT/SIGTERM or end of scenario).")
    add_service_args(p, PlantConfig)   # every option: a field of PlantConfig
    p.set_defaults(func=_run_plant)


def _run_plant(args) -> int:
    # the services are imported when run, not when the parser is built (and the JSON physics,
    # which loads numba, only for its profile: --kernels numpy never loads it)
    start_service(args)
    cfg = from_args(PlantConfig, args)
    if cfg.profile == "ardupilot-json":
        from plant_sim.json_physics import JsonPhysicsService
        return serve("plant", cfg, JsonPhysicsService, args)
    from plant_sim.service import PlantService
    return serve("plant", cfg, PlantService, args)


def _bridge(sub) -> None:
    p = sub.add_parser(
        "bridge", help="run a controller as a MAVLink service",
        description="Receive the vehicle's ODOMETRY, run the controller (at each new state in "
        "lockstep, every Ts in real time on the newest state) and send AUV_WRENCH back. "
        "Stats are written on exit (SIGINT/SIGTERM).")
    add_service_args(p, BridgeConfig)   # every option: a field of BridgeConfig
    p.set_defaults(func=_run_bridge)


def _run_bridge(args) -> int:
    from bridge.service import BridgeService

    start_service(args)
    return serve("bridge", from_args(BridgeConfig, args), BridgeService, args)


def _sitl(sub) -> None:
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
    p.add_argument("--controller", choices=sorted((*PRESETS, GUIDED_CONTROLLER)),
                   default="mpc1", help=f"{GUIDED_CONTROLLER}: with --ardusub-sitl, ArduSub's "
                   "own GUIDED mode flies the target (SET_POSITION_TARGET_LOCAL_NED)")
    p.add_argument("--scenario", default="max-current")
    p.add_argument("--navigation", choices=MODES,
                   help="with --ardusub-sitl: the estimator's sensors: gps (SITL's simulated "
                   "GPS) or dvl (a DVL and a dock fix from the plant, GPS off); default the "
                   "scenario's [navigation] default, else gps")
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
    name, _, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not name or not name.replace("_", "").isalnum() or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"--ardusub-param must be NAME=NUMBER, got {text!r}")
    return name.upper(), v


def _run_sitl(args) -> int:
    from auv_hil.harness import ardusub_firmware, ardusub_report
    from auv_hil.harness.sitl import SitlOptions, print_table, run_sitl
    fw = ardusub_firmware.firmware_path(args.ardusub_sitl) if args.autopilot == "ardusub" else None
    if fw:
        res = run_sitl(SitlOptions(autopilot="ardusub", ardusub_sitl=fw, speedup=args.speedup,
                                   controller=args.controller, scenario=args.scenario,
                                   tlog=args.tlog, plot=args.plot,
                                   ardusub_params=dict(args.ardusub_param),
                                   navigation=args.navigation,
                                   progress=wanted_by(args)))
        ardusub_report.print_table([res])
        if args.json:
            write_json(args.json, res)
        return 0
    res = run_sitl(SitlOptions(transport=args.transport,
                               clock=clock_for(args.clock, args.autopilot == "ardusub"),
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


def _warm_json_sensors() -> float:
    """Compile the ardupilot-json plant's kernels (a service's, so the launcher does it): its
    sensors, its compiled frame and loop, which the service loads when it is built; the
    seconds it took."""
    import time

    from auv_hil.harness.procs import free_port
    from plant_sim.config import PlantConfig
    from plant_sim.json_physics import JsonPhysicsService
    t0 = time.perf_counter()
    JsonPhysicsService(PlantConfig(scenario="bluerov2-docking", release="never",
                                   listen=f"udp://127.0.0.1:{free_port()}")).close()
    return time.perf_counter() - t0


def _run_warm_cache(args) -> int:
    from auv_hil.harness.warm import warm_cache
    r = warm_cache(progress=wanted_by(args))
    r["seconds"]["ardupilot_json_sensors"] = _warm_json_sensors()
    total = sum(r["seconds"].values())
    print(f"compiled-kernel cache warm in {r['cache_dir']}: {total:.1f} s "
          + ", ".join(f"{k} {v:.1f} s" for k, v in r["seconds"].items()))
    return 0


REGISTRY = [_plant, _bridge, _sitl, _bench, _fuzz, _flood, _router, _soak, _warm_cache]
