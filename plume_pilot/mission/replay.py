"""Replay of the arrival rule on a logged track: what a variant of ``arrival`` would have
decided, from the positions, readings, detections and wind a flight logged
(``trajectory.csv``), without flying.

Its limit: the replay is exact only up to the first point where the variant would have
changed what the vehicle did (an exit, a return, a declaration the flight did not make).
From there on the logged track is no longer the one the variant would have flown, so only
the first difference (typically: a declaration, its time and its estimate) is evidence;
whether the flight would then have reached the source is the closed loop's to say.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plume_pilot.detector import DetectorParams, OdourDetector
from plume_pilot.mission.schema import Arrival
from plume_pilot.mission.source import ArrivalPhase, ArrivalRule

# The runner's phases in which the search (and so the arrival rule) runs.
_SEARCH_PHASES = ("SEARCH", "SWEEP")


@dataclass(frozen=True)
class TrackRow:
    """One logged search step: vehicle time, position (north, east), the reading detection
    used, whether it was a detection, the wind the pilot used, the command flown and the
    sensor's raw (newest) reading."""

    t_s: float
    ne_m: tuple[float, float]
    reading: float
    detected: bool
    wind_ne_m_s: tuple[float, float] | None
    cmd_ne_m_s: tuple[float, float]
    raw: float = math.nan


@dataclass(frozen=True)
class Decision:
    """The replayed rule's first declaration: when, the estimate, and why."""

    t_s: float
    north_m: float
    east_m: float
    reason: str


def _f(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_track(path: Path) -> Iterator[TrackRow]:
    """The search steps of a flight's ``trajectory.csv``."""
    with open(path, newline="") as fh:
        for s in csv.DictReader(fh):
            if s["phase"] not in _SEARCH_PHASES:
                continue
            w = (_f(s["wind_n_m_s"]), _f(s["wind_e_m_s"]))
            yield TrackRow(
                t_s=float(s["t_s"]),
                ne_m=(float(s["north_m"]), float(s["east_m"])),
                reading=_f(s["odour_peak"]),
                detected=s["detected"] == "True",
                wind_ne_m_s=w if all(math.isfinite(x) for x in w) else None,
                cmd_ne_m_s=(_f(s["cmd_n_m_s"]), _f(s["cmd_e_m_s"])),
                raw=_f(s.get("odour", "nan")),
            )


def feed(
    rows: Iterable[TrackRow], sensor: DetectorParams | None = None
) -> Iterator[tuple[TrackRow, float, bool]]:
    """Each row with the reading the arrival rule is given and whether it hears of a
    detection there, as ``PlumeSearch._on_detection`` feeds it: with ``sensor`` (the
    flight's, threshold filled in, compensating) the logged detections made while the sensor
    is in odour now, with the concentration it is in (``OdourDetector.present``, recomputed
    from the raw readings); else every logged detection with its logged reading."""
    det = OdourDetector(sensor) if sensor is not None and sensor.compensates else None
    for r in rows:
        if det is None:
            yield r, r.reading, r.detected
            continue
        det.update(np.array([r.raw]), t_s=r.t_s)
        yield r, float(det.present[0]), r.detected and bool(det.in_odour()[0])


def replay_steps(
    rows: Iterable[TrackRow], cfg: Arrival, sensor: DetectorParams | None = None
) -> Iterator[tuple[TrackRow, ArrivalRule]]:
    """``cfg``'s rule fed the logged ``rows`` as :func:`feed` says, the logged command
    standing in for the navigator's: after each row, that row and the rule."""
    rule = ArrivalRule(cfg)
    for r, reading, heard in feed(rows, sensor):
        if heard:
            rule.on_detection(r.t_s, r.ne_m, reading)
        rule.step(r.t_s, r.ne_m, r.cmd_ne_m_s, r.wind_ne_m_s)
        yield r, rule


def replay(rows: Iterable[TrackRow], cfg: Arrival, sensor: DetectorParams | None = None) -> Decision | None:
    """The first declaration ``cfg``'s rule makes on the logged ``rows`` (None: none), fed as
    :func:`feed` says (``sensor``: as the search feeds it now; None: every logged detection,
    as flown before the arrival read the sensor's present concentration). The logged
    command stands in for the navigator's (the leash and the exits depend on the position
    only; the rule's own velocities are not flown in a replay)."""
    for r, rule in replay_steps(rows, cfg, sensor):
        if rule.declared_phase:
            e = rule.declared
            assert e is not None  # declared_phase
            reason = rule.reason() if rule.phase in (ArrivalPhase.PASS, ArrivalPhase.GOTO) else ""
            return Decision(r.t_s, e.north_m, e.east_m, reason)
    return None
