"""Strategies side by side on the same worlds, from their ``plume-pilot experiment``
outputs (``plume_pilot.report.strategies`` compares them; ``plume-pilot experiment`` with
several such files writes the same table into REPRODUCTION.md).

``python -m plume_pilot.infotaxis_compare NAME=DIR ... OUT`` writes OUT/strategies.md and
OUT/strategies.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

from plume_pilot.report.strategies import compare, write

__all__ = ["compare", "main", "write"]


def main(argv: list[str]) -> int:
    if len(argv) < 2 or any("=" not in a for a in argv[:-1]):
        print("usage: python -m plume_pilot.infotaxis_compare NAME=DIR [NAME=DIR ...] OUT", file=sys.stderr)
        return 2
    outputs = {a.split("=", 1)[0]: Path(a.split("=", 1)[1]) for a in argv[:-1]}
    for name, d in outputs.items():
        if not (d / "flights.csv").is_file():
            print(f"error: {name}: no flights.csv in {d}", file=sys.stderr)
            return 2
    records, same = compare(outputs)
    write(records, same, Path(argv[-1]))
    print((Path(argv[-1]) / "strategies.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
