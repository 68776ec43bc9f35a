"""Command line: ``plume-pilot fly | sitl | demo | experiment | bench | campaign``.

Thin by design: one module per face registers its parser (``register(subparsers)``) and a
handler that parses, calls the library functions a user would script with, and maps the
outcome to an exit code: 0 success, 1 ended without success, 2 bad input, 3 link or
vehicle failure, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys

from plume_pilot.cli import bench, campaign, demo, experiment, fly, sitl
from plume_pilot.cli.common import HelpFormatter


def version() -> str:
    """The installed distribution's version (package metadata); the source tree's when run
    from a checkout that is not installed."""
    from importlib import metadata

    try:
        return metadata.version("plume-pilot")
    except metadata.PackageNotFoundError:
        from plume_pilot import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plume-pilot",
        description=(
            "Find the source of an odour plume with a drone, using the moth-inspired "
            "'puff crossing time' strategy of Liberzon et al. (PLoS ONE 2018)."
        ),
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for face in (fly, sitl, demo, experiment, bench, campaign):
        face.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        # No command: the overview is what was asked for.
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as e:
        # A handler that turned SIGTERM into the interrupt names it; Ctrl-C carries nothing.
        print(f"interrupted ({e})" if str(e) else "interrupted", file=sys.stderr)
        return 130
