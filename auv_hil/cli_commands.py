"""Subcommand registrations for ``auv-hil`` (each adds its parser and its handler)."""

from __future__ import annotations

import argparse

from .cli import floats, positive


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
    from .simulate import simulate_open_loop, write_csv
    rows = simulate_open_loop(args.scenario, args.wrench, args.duration, args.vehicle)
    write_csv(args.out, rows)
    t, *x = rows[-1]
    print(f"wrote {len(rows)} rows to {args.out}; final t = {t:.2f} s, "
          f"eta = [{', '.join(f'{v:.4f}' for v in x[:6])}], "
          f"nu = [{', '.join(f'{v:.4f}' for v in x[6:])}]")
    return 0


REGISTRY = [_simulate]
