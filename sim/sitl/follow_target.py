"""PX4's follow-target mode (AUTO.FOLLOW_TARGET): FOLLOW_TARGET messages give the target's
position and velocity; the vehicle keeps FLW_TGT_DST metres from it at FLW_TGT_FA degrees
from the target's direction of travel, at FLW_TGT_HT metres up, as
``FlightTaskAutoFollowTarget`` flies it (sim/sitl/CONTRACT.md, "Follow target"). PX4's
smoothing filters (target estimator gains FLW_TGT_RS, the offset and angle low-passes) are
not modelled: the vehicle's own position loop is the only lag.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.kinematics import KinematicState
from sim.sitl.outputs import SimClock
from sim.sitl.params import ParamTable
from sim.sitl.scenario import HomeParams
from sim.sitl.telemetry import EARTH_RADIUS_M

# TargetEstimator.hpp GNSS_MESSAGE_STALE_TIMEOUT_MS: the target is lost after 3 s of silence.
STALE_TIMEOUT_S = 3.0
# FlightTaskAutoFollowTarget.hpp: no horizontal control until within 3 m of the altitude;
# the target's direction of travel is taken only above 0.1 m/s (TargetEstimator.hpp
# MINIMUM_SPEED_FOR_TARGET_MOVING).
ALT_ACCEPTANCE_M = 3.0
MIN_SPEED_FOR_HEADING_M_S = 0.1
# FlightTaskAutoFollowTarget.hpp MINIMUM_SAFETY_ALTITUDE: below 1 m above the ground it
# climbs instead (flat ground: never lower than 1 m).
MIN_SAFETY_ALT_M = 1.0
# follow_target_params.c FLW_TGT_ALT_M: 0 constant height above home, 1 terrain (flat ground
# here: the same), 2 the target's own altitude plus FLW_TGT_HT.
ALT_TRACK_TARGET = 2


class FollowTarget:
    msg_ids = frozenset({mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET})

    def __init__(
        self,
        state: KinematicState,
        params: ParamTable,
        clock: SimClock,
        home: HomeParams,
    ) -> None:
        self.s = state
        self.params = params
        self.clock = clock
        self.home = home
        self.target_ned: tuple[float, float, float] | None = None
        self.target_vel: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.heard_us: int | None = None
        self.offset_ne = (1.0, 0.0)

    def start(self) -> None:
        """Entering the mode: PX4 activate() points the offset along the vehicle's heading
        (``cos yaw, -sin yaw``) until the target moves."""
        y = self.s.yaw_rad
        self.offset_ne = (math.cos(y), -math.sin(y))

    def mode_changed(self, left: bool, entered: bool) -> None:
        if entered:
            self.start()

    def enterable(self) -> bool:
        return True  # PX4 enters AUTO.FOLLOW_TARGET without a target (it holds)

    def yaw_rate(self) -> float:
        return 0.0  # the yaw towards the target is not modelled

    def handle(self, msg) -> None:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (math.isfinite(msg.alt) and abs(lat) <= 90 and abs(lon) <= 180):
            return
        h = self.home  # flat earth about the scenario's origin, as every lat/lon read here
        n = math.radians(lat - h.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon - h.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))
        self.target_ned = (n, e, -(msg.alt - h.alt_m))
        vel = tuple(float(v) if math.isfinite(v) else 0.0 for v in msg.vel)
        self.target_vel = vel
        self.heard_us = self.clock.t_us

    def valid(self) -> bool:
        return self.heard_us is not None and self.clock.t_us - self.heard_us <= STALE_TIMEOUT_S * 1e6

    def desired_ned(self) -> tuple[float, float, float] | None:
        """Where FlightTaskAutoFollowTarget puts the vehicle (None: no live target)."""
        if not self.valid():
            return None
        assert self.target_ned is not None  # valid(): heard, so set
        tn, te, td = self.target_ned
        vn, ve = self.target_vel[0], self.target_vel[1]
        speed = math.hypot(vn, ve)
        if speed > MIN_SPEED_FOR_HEADING_M_S:
            a = math.radians(self.params["FLW_TGT_FA"])
            un, ue = vn / speed, ve / speed
            self.offset_ne = (math.cos(a) * un - math.sin(a) * ue, math.sin(a) * un + math.cos(a) * ue)
        on, oe = self.offset_ne
        norm = math.hypot(on, oe) or 1.0
        dist = self.params["FLW_TGT_DST"]
        height = self.params["FLW_TGT_HT"]
        if int(self.params["FLW_TGT_ALT_M"]) == ALT_TRACK_TARGET:
            d = td - height
        else:  # calculate_drone_desired_position: at least FLW_TGT_HT above home
            d = min(self.s.pos[2], self.s.home_ned[2] - height)
        d = min(d, self.s.home_ned[2] - MIN_SAFETY_ALT_M)
        return tn + on / norm * dist, te + oe / norm * dist, d

    def velocity(self, tau_s: float) -> tuple[float, float, float]:
        """The commanded NED velocity: altitude first, then the position beside the target;
        without a live target, hold the altitude and stop (PX4: no xy setpoint, zero xy
        velocity)."""
        p = self.s.pos
        want = self.desired_ned()
        if want is None:
            return 0.0, 0.0, 0.0
        vd = (want[2] - p[2]) / tau_s
        if abs(want[2] - p[2]) >= ALT_ACCEPTANCE_M:
            return 0.0, 0.0, vd
        vn, ve = self.target_vel[0], self.target_vel[1]
        return (want[0] - p[0]) / tau_s + vn, (want[1] - p[1]) / tau_s + ve, vd
