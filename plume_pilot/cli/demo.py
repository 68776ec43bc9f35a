"""``plume-pilot demo``: fly the moth strategy against the bundled SITL, one command, judged
by the simulator's ground truth (library: ``plume_pilot.demo``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plume_common import resources
from plume_pilot.cli.common import HelpFormatter, cli_error, end_action_text, nonnegative_int, positive_float


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="fly the moth strategy against the bundled SITL (no arguments needed)",
        description="Start the bundled SITL autopilot, fly missions/demo.yaml, print the outcome "
        "judged by the simulator's ground truth, write logs and a PNG.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--mission", default=str(resources.demo_mission()), help=argparse.SUPPRESS)
    p.add_argument("--scenario", default=str(resources.demo_scenario()), help=argparse.SUPPRESS)
    p.add_argument("--out", help="output directory (default: ./plume-pilot-demo/<timestamp>)")
    # Default lockstep: the SITL waits for the pilot and the pilot for the SITL, as fast as both
    # processes allow, and the same flight every run for a seed. --speed K runs the SITL at a
    # fixed K x real time instead (how a real SITL behaves: at 20x a 50 ms stall of the
    # machine is a whole second of vehicle time without setpoints).
    p.add_argument(
        "--speed",
        type=positive_float,
        default=None,
        help="run the SITL at this speed-up factor (> 0) (sim s per wall s) instead of in lockstep",
    )
    p.add_argument(
        "--autopilot", choices=("px4", "ardupilot"), default="px4", help="which autopilot the SITL behaves as"
    )
    p.add_argument(
        "--seed", type=nonnegative_int, default=0, help="the SITL's seed (wind, plume, sensor noise; >= 0)"
    )
    p.add_argument("--quiet", action="store_true", help="no status lines during the flight")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot.demo import SitlExited, run_demo
    from plume_pilot.vehicle import VehicleError

    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        try:  # before starting anything: an unusable --out is bad input
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            return cli_error("demo", f"--out {out_dir}: cannot create the directory ({e.strerror or e})")
    try:
        r = run_demo(
            resources.resolve(args.mission),
            resources.resolve(args.scenario),
            out_dir=out_dir,
            speed=args.speed,
            autopilot=args.autopilot,
            seed=args.seed,
            quiet=args.quiet,
            # At once, from the watching thread; one write, so it is never split by a status line.
            on_sitl_exit=lambda text: (sys.stderr.write(f"plume-pilot demo: {text}\n"), sys.stderr.flush()),
        )
    except ConfigError as e:
        return cli_error("demo", str(e))
    except SitlExited:
        return 3  # on_sitl_exit said why, with the SITL's log
    except VehicleError as e:
        print(f"plume-pilot demo: {e} (SITL log in the output directory)", file=sys.stderr)
        return 3
    return _reported(r)


def _reported(r: dict) -> int:
    """The pilot's outcome beside the ground truth's verdict; the exit code."""
    p, f, v = r["pilot"], r["truth_final"], r["verdict"]
    print(f"pilot: {p['outcome']} ({p['reason']}); {p['autopilot']}, {end_action_text(p['end_action'])}")
    if f is None:
        print("truth: no final record from the SITL")
        return 3
    cross = (
        f"crossed the source line at y = {v['crossing_y_m']:+.2f} m"
        if v["crossed_source_line"]
        else "did not cross the source line"
    )
    print(
        f"truth: closest approach to the source during the search {v['closest_approach_m']:.2f} m "
        f"(success radius {v['success_radius_m']:g} m); {cross}; "
        f"autopilot failsafes: {', '.join(v['autopilot_failsafes']) or 'none'}"
    )
    if "source_estimate_error_m" in v:
        est = p["source_estimate"]
        ned = est["ned_m"]
        spread = f" +- {est['uncertainty_m']:.1f} m" if est.get("uncertainty_m") is not None else ""
        print(
            f"pilot's source estimate ({est.get('how', 'upwind edge of detections')}) "
            f"N {ned[0]:.1f} E {ned[1]:.1f} (local NED){spread}: "
            f"{v['source_estimate_error_m']:.2f} m from the true source"
        )
    claim = "declared arrival" if v["arrival_declared"] else f"did not declare arrival ({p['outcome']})"
    agree = "agrees with the truth" if v["pilot_claim_correct"] else "DISAGREES with the truth"
    print(f"pilot {claim}: {agree}")
    print(f"result (ground truth): {'SUCCESS, reached the source' if v['success'] else 'NOT REACHED'}")
    print(
        f"logs: {r['out_dir']} (flight.tlog, trajectory.csv, events.log, summary.json, truth.jsonl, "
        "verdict.json"
        f"{', flight.png' if r['png'] else ''})"
    )
    return 0 if v["success"] else 1
