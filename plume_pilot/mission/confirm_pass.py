"""The confirming pass's path, flown once arrival is declared: from the estimate upwind to
the pass's end, straight or zigzagging across the wind.

A vehicle that leaves a narrow plume through its side (the measured wind some degrees off
the plume's axis, a gust pushing the vehicle across) meets clean air as it would upwind of
the source; a straight pass along the measured wind then misses the plume's continuation.
A zigzag ``width_m`` either side of the line looks for it there.
"""

from __future__ import annotations

import math

Vec2 = tuple[float, float]


def pass_waypoints(start_ne_m: Vec2, end_ne_m: Vec2, downwind: Vec2, width_m: float | None) -> list[Vec2]:
    """The waypoints after ``start_ne_m`` (the estimate) up to ``end_ne_m`` (the pass's
    end): just the end (``width_m`` None), or legs alternating ``width_m`` either side of
    the line, each advancing upwind by at most ``width_m`` (so each crosses the line at
    45 degrees or steeper), then the end."""
    if width_m is None:
        return [end_ne_m]
    length_m = math.hypot(end_ne_m[0] - start_ne_m[0], end_ne_m[1] - start_ne_m[1])
    n_legs = max(2, math.ceil(length_m / width_m))
    cross = (-downwind[1], downwind[0])
    points: list[Vec2] = []
    for k in range(1, n_legs + 1):
        f = k / n_legs
        side = width_m if k % 2 else -width_m
        points.append(
            (
                start_ne_m[0] + f * (end_ne_m[0] - start_ne_m[0]) + side * cross[0],
                start_ne_m[1] + f * (end_ne_m[1] - start_ne_m[1]) + side * cross[1],
            )
        )
    points.append(end_ne_m)
    return points
