"""ArduCopter's FOLLOW mode (custom mode 23) and the AP_Follow library behind it: another
system's GLOBAL_POSITION_INT or FOLLOW_TARGET gives the lead's position and velocity; the
copter flies at the FOLL_OFS_X/Y/Z offset from it (FOLL_OFS_TYPE 0 north-east-down, 1 turned
with the lead's heading), offsets that are all zero being set on the first update to where the
copter is then, and cleared again on leaving the mode (sim/sitl/CONTRACT.md, "ArduCopter
FOLLOW"). Every MAVLink message passes here first, as GCS_MAVLINK_Copter::packetReceived hands
each to AP_Follow::handle_msg before routing it.

The velocity it asks for is ModeFollow::run's (4.5): FOLL_POS_P times the error to the offset
point, held within AC_Avoid's stopping speed, plus the lead's velocity, within WPNAV_SPEED and
the climb/descent limits, and the heading FOLL_YAW_BEHAVE asks for. Not modelled: the mount
(FOLL_OPTIONS), AC_Avoid's fence limits (the fence acts on its own), the jitter
correction of the lead's timestamps (a message counts as heard when it arrives).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.commands import HANDLER_ERRORS
from sim.sitl.kinematics import KinematicState
from sim.sitl.outputs import SYSID, Outputs, SimClock
from sim.sitl.params import ParamTable
from sim.sitl.poscontrol import sqrt_controller
from sim.sitl.scenario import HomeParams
from sim.sitl.telemetry import EARTH_RADIUS_M

# AP_Follow.cpp: the lead is lost after 3 s without a position (AP_FOLLOW_TIMEOUT_MS); an
# automatically chosen lead is forgotten after 10 s (AP_FOLLOW_SYSID_TIMEOUT_MS).
TIMEOUT_S = 3.0
SYSID_TIMEOUT_S = 10.0
OFFSET_TYPE_RELATIVE = 1
# AP_Follow.h YawBehave: NONE 0, FACE_LEAD_VEHICLE 1, SAME_AS_LEAD_VEHICLE 2, DIR_OF_FLIGHT 3.
YAW_FACE_LEAD, YAW_SAME_AS_LEAD, YAW_DIR_OF_FLIGHT = 1, 2, 3
ALT_TYPE_RELATIVE = 1
OFFSETS = ("FOLL_OFS_X", "FOLL_OFS_Y", "FOLL_OFS_Z")
# FOLLOW_TARGET est_capabilities bits (AP_Follow::handle_follow_target_message).
CAP_POS, CAP_VEL, CAP_ATT = 1, 2, 8
# Copter's main loop (G_Dt at SCHED_LOOP_RATE 400 Hz), the dt of sqrt_controller's last step.
LOOP_DT_S = 1.0 / 400.0
# AC_PosControl.h POSCONTROL_POS_XY_P / POSCONTROL_POS_Z_P and AC_WPNav WPNAV_ACCEL_Z
# defaults, for a vehicle model without those parameters (ideal_lag).
_DEFAULT_GAINS = {"PSC_POSXY_P": 1.0, "PSC_POSZ_P": 1.0, "WPNAV_ACCEL_Z": 100.0}
_MSG_IDS = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET)


def _rotate(x: float, y: float, deg: float) -> tuple[float, float]:
    """AP_Follow::rotate_vector: clockwise by ``deg`` seen from above (north towards east)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return x * c - y * s, y * c + x * s


class ApFollow:
    def __init__(
        self, state: KinematicState, params: ParamTable, clock: SimClock, home: HomeParams, out: Outputs
    ) -> None:
        self.s = state
        self.params = params
        self.clock = clock
        self.home = home
        self.out = out
        self.target_ned: tuple[float, float, float] | None = None
        self.target_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.heard_us: int | None = None
        self.heading_deg = 0.0
        self.heading_us: int | None = None
        self.automatic_sysid = False
        self.offsets_were_zero = False
        self.yaw_target_rad: float | None = None  # FOLL_YAW_BEHAVE's heading, set by velocity()

    # ------------------------------------------------------------------ AP_Follow::handle_msg
    def packet_received(self, msg) -> None:
        """Every message, before routing: take the lead's position from it if it is one
        (hostile input is counted, never raised)."""
        if not self.out.link_up or msg is None or msg.get_type() == "BAD_DATA":
            return
        try:
            self._handle_msg(msg)
        except HANDLER_ERRORS as e:
            self.out.count("handler_errors")
            self.out.note(f"follow handler error {type(e).__name__}: {e}")

    def _handle_msg(self, msg) -> None:
        if self.automatic_sysid and not self._within(self.heard_us, SYSID_TIMEOUT_S):
            self.params.set("FOLL_SYSID", 0.0)  # the automatic choice times out
            self.automatic_sysid = False
        if msg.get_msgId() not in _MSG_IDS or not int(self.params["FOLL_ENABLE"]):
            return
        src = msg.get_srcSystem()
        sysid = int(self.params["FOLL_SYSID"])
        if src == SYSID or (sysid != 0 and src != sysid):
            self.out.count("follow_not_from_lead")  # our own id, or not the lead's
            return
        if msg.lat == 0 and msg.lon == 0:
            return  # "ignore message if lat and lon are (exactly) zero"
        ok = self._global_position_int(msg) if msg.get_msgId() == _MSG_IDS[0] else self._follow_target(msg)
        if not ok:
            return
        self.heard_us = self.clock.t_us
        if sysid == 0:
            self.params.set("FOLL_SYSID", float(src))
            self.automatic_sysid = True

    def _ned(self, lat_e7: int, lon_e7: int, down_m: float) -> tuple[float, float, float]:
        h = self.home  # flat earth about the scenario's origin, as every lat/lon read here
        n = math.radians(lat_e7 * 1e-7 - h.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon_e7 * 1e-7 - h.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))
        return n, e, down_m

    def _global_position_int(self, msg) -> bool:
        """handle_global_position_int_message: FOLL_ALT_TYPE 1 reads relative_alt (above
        home), 0 alt (AMSL); velocity in cm/s; hdg when <= 36000 cdeg."""
        if int(self.params["FOLL_ALT_TYPE"]) == ALT_TYPE_RELATIVE:
            down = self.s.home_ned[2] - msg.relative_alt * 1e-3
        else:
            down = self.home.alt_m - msg.alt * 1e-3
        self.target_ned = self._ned(msg.lat, msg.lon, down)
        self.target_vel = (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
        if msg.hdg <= 36000:
            self.heading_deg, self.heading_us = msg.hdg * 0.01, self.clock.t_us
        return True

    def _follow_target(self, msg) -> bool:
        """handle_follow_target_message: needs the position bit; alt is AMSL; velocity and
        attitude (its yaw is the heading) only with their bits. Non-finite floats, on which
        ArduPilot's float-to-int conversion is undefined, drop the message here."""
        if not msg.est_capabilities & CAP_POS:
            return False
        q = [float(v) for v in msg.attitude_q]
        used = [msg.alt, *msg.vel[:3], *(q if msg.est_capabilities & CAP_ATT else ())]
        if not all(math.isfinite(v) for v in used):
            self.out.count("follow_non_finite")
            return False
        self.target_ned = self._ned(msg.lat, msg.lon, self.home.alt_m - msg.alt)
        vel = tuple(float(v) for v in msg.vel[:3]) if msg.est_capabilities & CAP_VEL else (0.0, 0.0, 0.0)
        self.target_vel = (vel[0], vel[1], vel[2])
        if msg.est_capabilities & CAP_ATT:
            w, x, y, z = q
            self.heading_deg = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
            self.heading_us = self.clock.t_us
        return True

    def _within(self, t_us: int | None, timeout_s: float) -> bool:
        return t_us is not None and self.clock.t_us - t_us <= timeout_s * 1e6

    def _heading_valid(self) -> bool:
        return self._within(self.heading_us, TIMEOUT_S)  # get_target_heading_deg

    def have_target(self) -> bool:
        return bool(int(self.params["FOLL_ENABLE"])) and self._within(self.heard_us, TIMEOUT_S)

    # ------------------------------------------------------------------ ModeFollow
    def enterable(self) -> bool:
        """ModeFollow::init: refused unless FOLL_ENABLE (then ModeGuided::init, which
        accepts); a lead need not have been heard."""
        if not int(self.params["FOLL_ENABLE"]):
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Set FOLL_ENABLE = 1")
            return False
        return True

    def mode_changed(self, left: bool, entered: bool) -> None:
        """ModeFollow::exit -> AP_Follow::clear_offsets_if_required: offsets that were set
        automatically go back to zero."""
        if left and not entered and self.offsets_were_zero:
            for name in OFFSETS:
                self.params.set(name, 0.0)
        if left:
            self.offsets_were_zero = False

    def dist_and_vel(self) -> tuple[list[float], list[float], tuple[float, ...]] | None:
        """get_target_dist_and_vel_ned: the vector to the lead, the error to the offset point
        and the lead's velocity (NED, m, m/s); None without a live lead within FOLL_DIST_MAX,
        or without the heading that relative offsets need."""
        if not self.have_target():
            return None
        assert self.target_ned is not None  # heard, so set
        dt = (self.clock.t_us - (self.heard_us or 0)) * 1e-6
        vel = self.target_vel
        # get_target_position_and_velocity: projected along its velocity since heard.
        dist = [self.target_ned[i] + vel[i] * dt - self.s.pos[i] for i in range(3)]
        dist_max = self.params["FOLL_DIST_MAX"]
        if dist_max > 0 and math.sqrt(sum(d * d for d in dist)) > dist_max:
            return None
        self._init_offsets_if_required(dist)
        ofs = [self.params[n] for n in OFFSETS]
        if any(ofs) and int(self.params["FOLL_OFS_TYPE"]) == OFFSET_TYPE_RELATIVE:
            if not self._heading_valid():
                return None
            ofs[0], ofs[1] = _rotate(ofs[0], ofs[1], self.heading_deg)
        return dist, [dist[i] + ofs[i] for i in range(3)], vel

    def _init_offsets_if_required(self, dist: list[float]) -> None:
        """init_offsets_if_required: zero offsets become where the copter is from the lead,
        turned into the lead's frame for FOLL_OFS_TYPE 1 with a heading, else NED (and
        FOLL_OFS_TYPE set to 0)."""
        if any(self.params[n] for n in OFFSETS):
            return
        self.offsets_were_zero = True
        x, y, z = -dist[0], -dist[1], -dist[2]
        relative = int(self.params["FOLL_OFS_TYPE"]) == OFFSET_TYPE_RELATIVE
        if relative and self._heading_valid():
            x, y = _rotate(x, y, -self.heading_deg)
            text = "Relative follow offset loaded"
        else:
            self.params.set("FOLL_OFS_TYPE", 0.0)
            text = "N-E-D follow offset loaded"
        for name, v in zip(OFFSETS, (x, y, z), strict=True):
            self.params.set(name, v)
        self.out.statustext(mavlink.MAV_SEVERITY_INFO, text)

    def _gain(self, name: str) -> float:
        return self.params[name] if name in self.params else _DEFAULT_GAINS[name]

    def velocity(self, tau_s: float) -> tuple[float, float, float]:
        """ModeFollow::run (ArduCopter 4.5): the velocity handed to GUIDED's velocity
        controller; zero (stop and hold) without a live lead, and nothing on the ground."""
        del tau_s  # FOLL_POS_P is the gain here, not the vehicle's position time constant
        self.yaw_target_rad = None
        if not self.s.armed or self.s.on_ground:
            return 0.0, 0.0, 0.0
        got = self.dist_and_vel()
        if got is None:
            return 0.0, 0.0, 0.0
        dist, (en, ee, ed), (tn, te, td) = got
        kp = self.params["FOLL_POS_P"]
        vn, ve, vd = en * kp, ee * kp, ed * kp
        # AC_Avoid::limit_velocity_2D along the desired direction: no faster than can stop
        # at half the acceleration within the distance left.
        sp = math.hypot(vn, ve)
        if sp > 0:
            pr = self.params
            vmax = sqrt_controller(
                math.hypot(en, ee), self._gain("PSC_POSXY_P"), pr.max_accel_m_s2 * 0.5, LOOP_DT_S
            )
            if sp > vmax:
                vn, ve = vn * vmax / sp, ve * vmax / sp
        accel_z = self._gain("WPNAV_ACCEL_Z") * 0.01 * 0.5
        vz_max = sqrt_controller(abs(ed), self._gain("PSC_POSZ_P"), accel_z, LOOP_DT_S)
        vd = max(-vz_max, min(vd, vz_max))
        vn, ve, vd = vn + tn, ve + te, vd + td  # the lead's velocity as the baseline
        sp, lim = math.hypot(vn, ve), self.params.max_speed_m_s
        if sp > lim:
            vn, ve = vn * lim / sp, ve * lim / sp
        vd = max(-self.params.max_climb_m_s, min(vd, self.params.max_descent_m_s))
        self.yaw_target_rad = self._yaw_target(dist, vn, ve)
        return vn, ve, vd

    def _yaw_target(self, dist: list[float], vn: float, ve: float) -> float | None:
        """ModeFollow::run's FOLL_YAW_BEHAVE: 1 face the lead (more than 1 m away), 2 the
        lead's heading, 3 the direction of flight (faster than 1 m/s); 0 or none: no yaw."""
        behave = int(self.params["FOLL_YAW_BEHAVE"])
        if behave == YAW_FACE_LEAD and dist[0] ** 2 + dist[1] ** 2 > 1.0:
            return math.atan2(dist[1], dist[0])
        if behave == YAW_SAME_AS_LEAD and self._heading_valid():
            return math.radians(self.heading_deg)
        if behave == YAW_DIR_OF_FLIGHT and vn * vn + ve * ve > 1.0:
            return math.atan2(ve, vn)
        return None

    def yaw_rate(self) -> float:
        """Towards the yaw target as the SITL turns to any yaw angle (error / 0.3 s, within
        the yaw-rate limit); no target: hold the heading."""
        if self.yaw_target_rad is None:
            return 0.0
        return ((self.yaw_target_rad - self.s.yaw_rad + math.pi) % (2 * math.pi) - math.pi) / 0.3
