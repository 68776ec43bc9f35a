"""Command line: ``plume-pilot fly | sitl | demo | experiment | bench``.

Thin by design: each subcommand's module registers its own parser and handler
(``register(subparsers)``), and the handlers call the same importable functions a user
would script with. Exit codes: 0 success, 1 ended without success, 2 bad input,
3 link or vehicle failure, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Subcommand modules; each defines ``register(subparsers) -> None`` and sets
# ``func(args) -> int`` on its parser.
_COMMANDS = (
    "plume_pilot.fly",
    "plume_pilot.sitl_cli",
    "plume_pilot.demo",
    "plume_pilot.experiment",
    "plume_pilot.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plume-pilot",
        description=(
            "Find the source of an odour plume with a drone, using the moth-inspired "
            "'puff crossing time' strategy of Liberzon et al. (PLoS ONE 2018)."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
