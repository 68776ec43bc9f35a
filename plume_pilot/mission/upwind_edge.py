"""The detections' upwind edge per plume episode and the source estimate from it
(:class:`UpwindEdge`, :class:`SourceEstimate`): upwind of a point source there is no odour,
so the most upwind detection bounds the source."""

from __future__ import annotations

import math
from dataclasses import dataclass

from plume_pilot.mission.schema import Arrival
from plume_pilot.mission.wind_frame import Vec2, WindFrame


@dataclass(frozen=True)
class SourceEstimate:
    """Where the pilot believes the source is (local NED north/east, m), how sure it is (m)
    and from how many plume re-entries."""

    north_m: float
    east_m: float
    uncertainty_m: float
    n_reentries: int
    edge_odour: float  # the strongest reading among the edge detections

    def as_dict(self) -> dict:
        return {
            "north_m": self.north_m,
            "east_m": self.east_m,
            "uncertainty_m": self.uncertainty_m,
            "n_reentries": self.n_reentries,
        }


class UpwindEdge:
    """The detections' upwind edge. Each plume *episode* (from a re-entry to the next upwind
    exit) contributes its most upwind detection; the edge is the most upwind of them (a
    point source has no odour upwind of itself), the estimate lies ``edge_offset_m`` further
    upwind, and its uncertainty is the RMS distance from it of the episodes' edges since
    the edge last moved."""

    def __init__(self, cfg: Arrival, frame: WindFrame) -> None:
        self.cfg, self.frame = cfg, frame
        # (north, east, reading) of each ended episode's most upwind detection.
        self.episodes: list[tuple[float, float, float]] = []
        self._current: list[tuple[float, float, float]] = []
        self.last_ne_m: Vec2 | None = None
        self.strongest = 0.0
        # The episodes since the edge last moved upwind: those the estimate rests on.
        self.since = 0
        self.episode_peak = 0.0  # the strongest reading of the newest ended episode

    def add(self, ne_m: Vec2, reading: float) -> None:
        self._current.append((float(ne_m[0]), float(ne_m[1]), float(reading)))
        self.last_ne_m = (float(ne_m[0]), float(ne_m[1]))
        self.strongest = max(self.strongest, float(reading))

    def _most_upwind(self, points: list[tuple[float, float, float]]) -> tuple[float, float, float]:
        return min(points, key=lambda p: self.frame.along_m((p[0], p[1])))

    def edge(self, ended_only: bool = False) -> tuple[float, float, float] | None:
        """The most upwind detection (of the ended episodes only, if asked)."""
        cur = [self._most_upwind(self._current)] if self._current and not ended_only else []
        pts = self.episodes + cur
        return self._most_upwind(pts) if pts else None

    def end_episode(self) -> tuple[float, float, float] | None:
        """Close the current episode (an upwind exit); its most upwind detection, or None if
        it had no detection."""
        if not self._current:
            return None
        e = self._most_upwind(self._current)
        self.episodes.append(e)
        self.episode_peak = max(p[2] for p in self._current)
        self._current = []
        return e

    def edge_moved(self) -> None:
        """The newest ended episode moved the edge: earlier ones no longer count."""
        self.since = len(self.episodes) - 1

    def estimate(self, n_reentries: int) -> SourceEstimate | None:
        e = self.edge()
        if e is None:
            return None
        u = self.frame.downwind or (0.0, 0.0)
        off = self.cfg.edge_offset_m
        n, east = e[0] - off * u[0], e[1] - off * u[1]
        pts = self.episodes[self.since :] or [e]
        rms = math.sqrt(sum((p[0] - n) ** 2 + (p[1] - east) ** 2 for p in pts) / len(pts))
        return SourceEstimate(n, east, max(rms, self.cfg.min_uncertainty_m), n_reentries, e[2])
