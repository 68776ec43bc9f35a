"""ArduCopter's NAV_LOITER_TURNS in AUTO: move to the edge of the circle, then circle its
centre for the item's number of turns (CONTRACT.md "Mission commands"):

* ``AP_Mission::mavlink_int_to_mission_cmd``: turns = param1 (at most 255, whole turns),
  radius = |param3| m (whole metres; above 255 m stored / 10 and restored x 10), param3 < 0
  counter-clockwise;
* ``ModeAuto::circle_movetoedge_start``: radius 0 keeps CIRCLE_RADIUS; more than 3 m from
  the closest point of the circle, fly there first (``verify_circle``: reached as a waypoint);
* ``AC_Circle::calc_velocities``: the angular rate is CIRCLE_RATE (deg/s, positive
  clockwise), at most min(the waypoint speed, sqrt(0.5 accel radius)) / radius;
* ``ModeAuto::verify_circle``: done when the angle flown reaches turns x 2 pi.
"""

from __future__ import annotations

import math

from sim.sitl.mission_items import Item

EDGE_FLY_M = 3.0  # circle_movetoedge_start: "if more than 3m then fly to edge"


class LoiterTurns:
    """One LOITER_TURNS item being flown."""

    def __init__(
        self,
        it: Item,
        centre_ned: tuple[float, float, float],
        pos: list[float],
        yaw_rad: float,
        default_radius_m: float,
        rate_deg_s: float,
    ) -> None:
        self.centre = centre_ned
        r3 = abs(it.param3) if math.isfinite(it.param3) else 0.0
        radius = float(int(r3)) if r3 <= 255 else float(int(min(255.0, r3 * 0.1)) * 10)
        self.radius_m = radius if radius > 0 else default_radius_m
        p1 = it.param1 if math.isfinite(it.param1) else 0.0
        self.turns = int(min(255.0, max(0.0, p1)))
        ccw = it.param3 < 0
        self.rate_rad_s = math.radians(abs(rate_deg_s)) * (-1.0 if ccw else 1.0)
        cn, ce, cd = centre_ned
        dn, de = pos[0] - cn, pos[1] - ce
        d = math.hypot(dn, de)
        # AC_Circle::get_closest_point_on_circle: along the heading if at the centre.
        un, ue = (dn / d, de / d) if d > 1e-6 else (math.cos(yaw_rad), math.sin(yaw_rad))
        self.edge = (cn + un * self.radius_m, ce + ue * self.radius_m, cd)
        gap = math.dist(self.edge, (pos[0], pos[1], pos[2]))
        self.to_edge = gap > EDGE_FLY_M
        self.angle_rad = 0.0
        self.last_bearing = math.atan2(de, dn)

    def start_circling(self, pos: list[float]) -> None:
        self.to_edge = False
        self.last_bearing = math.atan2(pos[1] - self.centre[1], pos[0] - self.centre[0])

    def done(self) -> bool:
        return abs(self.angle_rad) >= self.turns * 2 * math.pi

    def velocity(
        self, pos: list[float], tau: float, speed_m_s: float, accel_m_s2: float
    ) -> tuple[float, float, float]:
        """Tangential speed at the limited angular rate plus a correction onto the radius;
        counts the angle flown about the centre."""
        cn, ce, cd = self.centre
        dn, de = pos[0] - cn, pos[1] - ce
        dist = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        self.angle_rad += (bearing - self.last_bearing + math.pi) % (2 * math.pi) - math.pi
        self.last_bearing = bearing
        r = self.radius_m
        w_max = min(speed_m_s, math.sqrt(0.5 * accel_m_s2 * r)) / r
        w = max(-w_max, min(self.rate_rad_s, w_max))
        un, ue = (dn / dist, de / dist) if dist > 1e-3 else (1.0, 0.0)
        v = w * r  # > 0 clockwise seen from above: north towards east
        k = (r - dist) / tau
        return -ue * v + un * k, un * v + ue * k, (cd - pos[2]) / tau
