"""The mission items that are not places to fly to: DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME,
CONDITION_YAW, DO_SET_ROI*, CONDITION_DELAY, and which a flavour refuses in flight. Each
rule is read from the flavour's source and cited in CONTRACT.md ("Mission commands"):

* PX4 runs the mission item by item (``MissionBase``): a command without a position is made
  current, executed (``MissionBlock::issue_command`` publishes it as a vehicle command, which
  Navigator / Commander handle) and counts as reached at once
  (``is_mission_item_reached_or_completed``); DO_JUMP is never current
  (``MissionBase::getNonJumpItem``). Its FeasibilityChecker refuses a mission with a command
  it does not fly (``checkMissionItemValidity``: CONDITION_DELAY among them).
* ArduPilot's AP_Mission keeps a current navigation command and runs the DO_ / CONDITION_
  commands that precede it, one after another, while it flies it (``advance_current_nav_cmd``,
  ``advance_current_do_cmd``); a CONDITION_ command holds back the commands after it, not
  the vehicle; the rest are dropped when the navigation command completes.

``MissionFlight`` owns the sequence; this class owns the state the commands leave (speeds,
home, yaw target, jump counts) and the per-flavour rules. Sans-I/O, time from the clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.kinematics import KinematicState
from sim.sitl.mission_items import Item
from sim.sitl.outputs import Outputs, SimClock
from sim.sitl.params import ParamTable

C = mavlink
JUMP = C.MAV_CMD_DO_JUMP
# PX4 FeasibilityChecker::checkMissionItemValidity: the commands a mission may hold (MAVLink
# numbers of its NAV_CMD_*; NAV_ROI 80 is parsed into DO_SET_ROI). Anything else rejects it.
PX4_FEASIBLE = frozenset(
    {16, 17, 19, 20, 21, 22, 31, 80, 84, 85, 93, 4501, 42600, 211, 177, 178, 179, 183, 189, 2003, 203}
    | {2000, 2001, 2500, 2501, 200, 204, 205, 1000, 1001, 201, 195, 196, 197, 206, 260, 214, 530}
    | {531, 532, 3000}
)
# AP_Mission::get_next_cmd gives up after this many jumps in one search.
APM_MAX_JUMP_LOOPS = 64
APM_JUMP_FOREVER = -1  # AP_MISSION_JUMP_REPEAT_FOREVER
PX4_MAX_REPEAT = 65535
# ArduCopter ModeAuto::verify_yaw: within 2 degrees of the target heading.
APM_YAW_DONE_RAD = math.radians(2.0)
YAW_TAU_S = 0.3  # the heading error -> yaw rate time constant the other modes use


def apm_is_nav(cmd: int) -> bool:
    """AP_Mission::is_nav_cmd: ids up to MAV_CMD_NAV_LAST (95), and NAV_SCRIPT_TIME /
    NAV_ATTITUDE_TIME."""
    return cmd <= C.MAV_CMD_NAV_LAST or cmd in (42702, 42703)


def px4_rejection(items: list[Item]) -> str | None:
    """The STATUSTEXT PX4's feasibility check sends for a mission it refuses, or None."""
    for i, it in enumerate(items):
        if it.command not in PX4_FEASIBLE:
            return f"Mission rejected: item {i + 1}: unsupported cmd: {it.command}"
    return None


class MissionCommands:
    """What the DO_ / CONDITION_ items leave behind, and the jump bookkeeping."""

    def __init__(
        self,
        px4: bool,
        state: KinematicState,
        params: ParamTable,
        clock: SimClock,
        out: Outputs,
        item_ne: Callable[[Item], tuple[float, float]],
    ) -> None:
        self.px4 = px4
        self.s = state
        self.params = params
        self.clock = clock
        self.out = out
        self.item_ne = item_ne
        self.on_home_changed: Callable[[], None] = lambda: None
        # Horizontal distance to the current navigation item's target (CONDITION_DISTANCE).
        self.target_distance_m: Callable[[], float] = lambda: math.inf
        self.reset()

    def reset(self) -> None:
        """A mission (re)started from its first item, or a new one stored."""
        self.jumps: dict[int, int] = {}  # DO_JUMP seq -> times taken
        self.speed_xy_m_s: float | None = None  # DO_CHANGE_SPEED, None: the vehicle's limit
        self.speed_up_m_s: float | None = None  # ArduPilot speed types 2 / 3
        self.speed_down_m_s: float | None = None
        self.yaw_target_rad: float | None = None  # ArduPilot CONDITION_YAW (fixed yaw)
        self.yaw_rate_max_rad_s: float | None = None
        self.roi_ne: tuple[float, float] | None = None  # DO_SET_ROI*: face this point
        self.cond_start_us: int | None = None  # ArduPilot: the running CONDITION_ command

    # ------------------------------------------------------------------ jumps
    def resolve(self, items: list[Item], seq: int) -> int | None:
        """The item flown from ``seq`` on, jumps followed and counted; None: the mission ends
        there (past its end, a jump to a target that does not exist, or jumps in a loop)."""
        for _ in range(APM_MAX_JUMP_LOOPS if not self.px4 else len(items) + 1):
            if not 0 <= seq < len(items):
                return None
            it = items[seq]
            if it.command != JUMP:
                return seq
            target, times = int(finite(it.param1, -1.0)), int(finite(it.param2))
            if self.px4:
                times = min(times, PX4_MAX_REPEAT)  # do_jump_repeat_count is a uint16
            lo = 0 if self.px4 else 1  # AP_Mission: target 0 (home) is invalid
            if not lo <= target < len(items):
                return None
            done = self.jumps.get(seq, 0)
            if (not self.px4 and times == APM_JUMP_FOREVER) or done < times:
                if self.px4 or times != APM_JUMP_FOREVER:
                    self.jumps[seq] = done + 1
                    if not self.px4:  # AP_Mission::increment_jump_times_run
                        self.out.statustext(C.MAV_SEVERITY_INFO, f"Mission: {seq} Jump {done + 1}/{times}")
                seq = target
            else:
                seq += 1
        return None

    # ------------------------------------------------------------------ executing
    def start(self, it: Item) -> None:
        """Execute a DO_ item, or start a CONDITION_ item (ArduPilot)."""
        cmd = it.command
        self.out.event("mission_command", seq=it.seq, command=cmd)
        if cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(it)
        elif cmd == C.MAV_CMD_DO_SET_HOME:
            self._set_home(it)
        elif cmd in (C.MAV_CMD_DO_SET_ROI, C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI_LOCATION):
            self._set_roi(it)
        elif cmd == C.MAV_CMD_DO_SET_ROI_NONE:
            self.roi_ne = None
        elif cmd == C.MAV_CMD_CONDITION_DELAY:
            self.cond_start_us = self.clock.t_us
        elif cmd == C.MAV_CMD_CONDITION_YAW:
            self._fixed_yaw(it)

    def done(self, it: Item) -> bool:
        """ArduPilot ModeAuto::verify_command for a started DO_ / CONDITION_ item (CONDITION_DELAY
        ``verify_wait_delay``, CONDITION_DISTANCE ``verify_within_distance``: nearer than
        param1 m to the navigation target, CONDITION_YAW ``verify_yaw``)."""
        cmd = it.command
        if cmd == C.MAV_CMD_CONDITION_DELAY:
            assert self.cond_start_us is not None  # started first
            return self.clock.t_us - self.cond_start_us > max(finite(it.param1), 0.0) * 1e6
        if cmd == C.MAV_CMD_CONDITION_DISTANCE:  # ModeAuto::verify_within_distance
            return self.target_distance_m() < max(finite(it.param1), 0.0)
        if cmd == C.MAV_CMD_CONDITION_YAW:
            if self.yaw_target_rad is None:
                return True
            return abs(_wrap(self.yaw_target_rad - self.s.yaw_rad)) <= APM_YAW_DONE_RAD
        return True  # DO_ commands complete at once (unmodelled ones included)

    def _change_speed(self, it: Item) -> None:
        """PX4 Navigator VEHICLE_CMD_DO_CHANGE_SPEED: param2 > 0 is the cruise speed whatever
        the speed type, else the default again. ArduCopter ModeAuto::do_change_speed: param2
        > 0 only; type 2 climb, 3 descent, else horizontal; <= 0 changes nothing."""
        v = finite(it.param2)
        if self.px4:
            self.speed_xy_m_s = v if v > 1.2e-7 else None
            return
        if v <= 0:
            return
        kind = int(finite(it.param1))
        if kind == C.SPEED_TYPE_CLIMB_SPEED:
            self.speed_up_m_s = v
        elif kind == C.SPEED_TYPE_DESCENT_SPEED:
            self.speed_down_m_s = v
        else:
            self.speed_xy_m_s = v

    def _set_home(self, it: Item) -> None:
        """PX4 Commander VEHICLE_CMD_DO_SET_HOME: param1 > 0.5 here, else the item's place;
        ArduCopter ModeAuto::do_set_home: param1 == 1 or a zero location: here. Only the
        horizontal home moves: the ground stays at its height (flat world)."""
        here = it.param1 > 0.5 if self.px4 else (it.param1 == 1 or (it.x == 0 and it.y == 0 and it.z == 0))
        if here:
            n, e = self.s.pos[0], self.s.pos[1]
        elif it.x == 0 and it.y == 0:
            return  # a zero place: ignored here (PX4 would take 0 N 0 E; CONTRACT.md)
        else:
            n, e = self.item_ne(it)
        self.s.home_ned = (n, e, self.s.home_ned[2])
        self.out.event("home_set", north_m=round(n, 3), east_m=round(e, 3), seq=it.seq)
        self.on_home_changed()

    def _set_roi(self, it: Item) -> None:
        """Face a location (PX4 MissionBase::heading_sp_update with MIS_MNT_YAW_CTL 0;
        ArduCopter ModeAuto::do_roi, auto_yaw.set_roi). DO_SET_ROI modes other than a
        location, and a zero location, clear it."""
        mode = int(finite(it.param1))
        roi_location = it.command == C.MAV_CMD_DO_SET_ROI_LOCATION or mode == C.MAV_ROI_LOCATION
        if roi_location and it.is_global and not (it.x == 0 and it.y == 0):
            self.roi_ne = self.item_ne(it)
        else:
            self.roi_ne = None

    def _fixed_yaw(self, it: Item) -> None:
        """ArduCopter ModeAuto::do_yaw -> auto_yaw.set_fixed_yaw(angle, rate, direction,
        relative): param1 deg, param2 deg/s (0: the vehicle's), param3 -1 ccw / 1 cw,
        param4 1 relative."""
        angle = math.radians(finite(it.param1))
        if it.param4 > 0:
            sign = -1.0 if it.param3 < 0 else 1.0
            target = self.s.yaw_rad + sign * angle
        else:
            target = angle
        self.yaw_target_rad = _wrap(target)
        rate = it.param2 if math.isfinite(it.param2) and it.param2 > 0 else None
        self.yaw_rate_max_rad_s = None if rate is None else math.radians(rate)
        self.roi_ne = None

    def nav_started(self) -> None:
        """ArduPilot: a new waypoint takes the yaw back (auto_yaw.set_mode_to_default)."""
        if not self.px4:
            self.yaw_target_rad = None

    # ------------------------------------------------------------------ what the vehicle flies
    def limit(self, v: tuple[float, float, float]) -> tuple[float, float, float]:
        """The mission velocity within the speeds DO_CHANGE_SPEED set."""
        vn, ve, vd = v
        cap = self.speed_xy_m_s
        h = math.hypot(vn, ve)
        if cap is not None and h > cap:
            vn, ve = vn * cap / h, ve * cap / h
        if self.speed_up_m_s is not None:
            vd = max(vd, -self.speed_up_m_s)
        if self.speed_down_m_s is not None:
            vd = min(vd, self.speed_down_m_s)
        return vn, ve, vd

    def yaw_rate(self) -> float:
        """The yaw rate a fixed yaw or a region of interest asks for (rad/s), else 0."""
        target = self.yaw_target_rad
        if target is None and self.roi_ne is not None:
            dn, de = self.roi_ne[0] - self.s.pos[0], self.roi_ne[1] - self.s.pos[1]
            if math.hypot(dn, de) > 1.0:
                target = math.atan2(de, dn)
        if target is None:
            return 0.0
        rate = _wrap(target - self.s.yaw_rad) / YAW_TAU_S
        rmax = self.yaw_rate_max_rad_s
        if rmax is not None:
            rate = max(-rmax, min(rate, rmax))
        return rate


def finite(v: float, default: float = 0.0) -> float:
    """A parameter as a number to compute with: NaN and infinities (which the flavours'
    integer casts do not define) are taken as ``default``."""
    return v if math.isfinite(v) else default


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
