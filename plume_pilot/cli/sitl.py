"""``plume-pilot sitl``: the bundled SITL autopilot, whose command line is the SITL's own
(``python -m sim.sitl``, sim.sitl.cli): the arguments are handed over as they are, so the
help, the errors and the exit codes are the SITL's. Loaded only when this command runs, so
no other command loads the simulator."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sitl",
        help="run the simulated autopilot + odour sensor (MAVLink 2)",
        # Every argument, -h included, is the SITL's: with no prefix character of its own,
        # this parser takes "--speed" as one more word to hand over.
        add_help=False,
        prefix_chars="\0",
    )
    p.add_argument("argv", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    p.set_defaults(func=run_sitl)


def run_sitl(args: argparse.Namespace) -> int:
    from sim.sitl.cli import main

    return main(args.argv, prog="plume-pilot sitl")
