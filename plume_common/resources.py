"""The bundled files of ``missions/``: the demo's mission and world, the SITL scenarios and
the paper experiments, found the same way from a source checkout and from an installed
wheel (where ``missions/`` ships as the package data ``plume_pilot.missions``). Shared by the
pilot's command line and the SITL's (``python -m sim.sitl``).

A path given on the command line is the user's file when it exists; otherwise, if it names a
bundled file (``missions/paper/ti_sweep.yaml`` or ``paper/ti_sweep.yaml``), the bundled copy.
"""

from __future__ import annotations

from pathlib import Path

# Both places, beside this package: an installed wheel puts missions/ in plume_pilot/missions
# next to plume_common/; a source checkout (or an editable install) has it at the top level.
# Found by path, not by importing plume_pilot.missions: the SITL's own command line uses
# this and loads nothing of the pilot.
_TOP = Path(__file__).resolve().parent.parent
_INSTALLED = _TOP / "plume_pilot" / "missions"
_CHECKOUT = _TOP / "missions"


def missions_dir() -> Path:
    """The folder of the bundled missions."""
    return _INSTALLED if (_INSTALLED / "demo.yaml").is_file() else _CHECKOUT


def mission_file(*parts: str) -> Path:
    """A bundled file by its path below ``missions/``, e.g. ``mission_file("sitl", "demo.yaml")``."""
    return missions_dir().joinpath(*parts)


def example_mission() -> Path:
    return mission_file("example.yaml")


def demo_mission() -> Path:
    return mission_file("demo.yaml")


def demo_scenario() -> Path:
    return mission_file("sitl", "demo.yaml")


def default_scenario() -> Path:
    return mission_file("sitl", "default.yaml")


def bench_mission() -> Path:
    return mission_file("bench.yaml")


def paper_dir() -> Path:
    return mission_file("paper")


def resolve(path: str | Path) -> Path:
    """``path`` if it exists (relative to the working directory); else the bundled file it
    names, with or without the leading ``missions/``; else ``path`` unchanged, so the
    caller's error names what the user typed."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    parts = p.parts
    if parts and parts[0] == "missions":
        parts = parts[1:]
    if parts and ".." not in parts:
        bundled = mission_file(*parts)
        if bundled.exists():
            return bundled
    return p
