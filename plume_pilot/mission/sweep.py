"""The plume-finding sweep: before the first detection, a zigzag across the mean wind that
advances upwind leg by leg, so a vehicle that starts outside the plume crosses it.

In a frame fixed at the point where the sweep began (axes along the current mean wind),
leg ``k`` (from 0) flies to the waypoint ``width_m / 2`` to one side of the start's
downwind line (alternating sides, the first to the left of downwind) and
``(k + 1) * leg_upwind_m`` upwind of the start: the first leg crosses half the width, the
others the whole width, each one ``leg_upwind_m`` further upwind. A leg ends at its
waypoint (within ``tolerance_m``) or after twice its nominal duration (a geofence clamp or
the wind can keep a vehicle from a waypoint; the sweep goes on). The mission's search ends
the sweep at the first detection (:class:`plume_pilot.mission.search.PlumeSearch`); the
navigator, or the straight-upwind baseline, takes over from there.

The plume-lost rule's sweep (``plume_lost.action: sweep``) starts at the newest detection;
once the near-source rules are engaged (a strong reading said the source is near, and it
lies upwind of every detection) it advances downwind, where the plume is, not upwind of a
source the vehicle may already have passed. With bounds (``plume_lost.sweep_upwind_limit_m``
/ ``sweep_downwind_limit_m``) the advance turns round at them, so the sweep stays over the
stretch of the plume its detections came from: a vehicle that lost the plume at the source
(with no reading strong enough to say so) sweeps back over it instead of flying on upwind
into air that never holds odour.
"""

from __future__ import annotations

import math

from plume_pilot.mission.rules import transit_velocity
from plume_pilot.mission.schema import SweepConfig

Vec2 = tuple[float, float]

# How far a waypoint counts as reached, m.
_TOLERANCE_M = 0.3


def sweep_waypoint(cfg: SweepConfig, k: int, upwind: bool = True) -> tuple[float, float]:
    """Leg ``k``'s waypoint in the sweep frame: (crosswind, left of downwind +; upwind +), m.
    ``upwind=False``: the legs advance downwind instead."""
    side = 1.0 if k % 2 == 0 else -1.0
    return (side * cfg.width_m / 2, (1.0 if upwind else -1.0) * (k + 1) * cfg.leg_upwind_m)


def leg_length_m(cfg: SweepConfig, k: int) -> float:
    """The length of leg ``k`` (the first crosses half the width), m."""
    across = cfg.width_m / 2 if k == 0 else cfg.width_m
    return math.hypot(across, cfg.leg_upwind_m)


def bounded_advance_m(
    step_m: float, k: int, upwind: bool, upwind_max_m: float, downwind_max_m: float
) -> float:
    """Leg ``k``'s advance (upwind +, m) when it turns round at ``upwind_max_m`` upwind and
    ``downwind_max_m`` downwind of the origin: it starts as :func:`sweep_waypoint`'s, moves
    ``step_m`` per leg, stops at a bound for one leg and turns back."""
    lo, hi = -downwind_max_m, upwind_max_m
    d = 1.0 if upwind else -1.0
    u = min(max(d * step_m, lo), hi)
    for _ in range(k):
        if (d > 0 and u >= hi) or (d < 0 and u <= lo):
            d = -d
        u = min(max(u + d * step_m, lo), hi)
    return float(u)


class CrosswindSweep:
    """The sweep's state: its origin, the leg flown and when it began (vehicle time).
    ``upwind_max_m`` / ``downwind_max_m``: bounds on the advance from the origin (m), where
    it turns round; None: it advances for good."""

    def __init__(
        self,
        cfg: SweepConfig,
        origin_ne_m: Vec2,
        t0_s: float,
        *,
        upwind: bool = True,
        upwind_max_m: float | None = None,
        downwind_max_m: float | None = None,
    ) -> None:
        self.cfg, self.upwind = cfg, upwind
        self.origin_ne_m = (float(origin_ne_m[0]), float(origin_ne_m[1]))
        self.bounds_m: tuple[float, float] | None = None
        if upwind_max_m is not None or downwind_max_m is not None:
            inf = math.inf
            self.bounds_m = (
                inf if upwind_max_m is None else upwind_max_m,
                inf if downwind_max_m is None else downwind_max_m,
            )
        self.leg = 0
        self._t_leg_s = t0_s

    def advance_m(self) -> float:
        """The current leg's advance from the origin, upwind positive, m."""
        if self.bounds_m is None:
            return sweep_waypoint(self.cfg, self.leg, self.upwind)[1]
        return bounded_advance_m(self.cfg.leg_upwind_m, self.leg, self.upwind, *self.bounds_m)

    def target_ne_m(self, downwind: Vec2) -> Vec2:
        """The current leg's waypoint in local NED (north, east) for the mean wind ``downwind``."""
        c = sweep_waypoint(self.cfg, self.leg, self.upwind)[0]
        up = self.advance_m()
        # Left of downwind: the downwind unit vector turned -90 deg (as the plume frame's y).
        left = (downwind[1], -downwind[0])
        o = self.origin_ne_m
        return (o[0] + c * left[0] - up * downwind[0], o[1] + c * left[1] - up * downwind[1])

    def velocity(self, t_s: float, pos_ne_m: Vec2, downwind: Vec2 | None) -> Vec2:
        """The velocity to fly now (zero before a usable mean wind)."""
        if downwind is None:
            return (0.0, 0.0)
        vel, dist = transit_velocity(pos_ne_m, self.target_ne_m(downwind), self.cfg.speed_m_s)
        timeout_s = 2.0 * leg_length_m(self.cfg, self.leg) / self.cfg.speed_m_s
        if dist <= _TOLERANCE_M or t_s - self._t_leg_s >= timeout_s:
            self.leg += 1
            self._t_leg_s = t_s
            vel, _ = transit_velocity(pos_ne_m, self.target_ne_m(downwind), self.cfg.speed_m_s)
        return vel
