"""Flying the uploaded mission in PX4 AUTO.MISSION / ArduPilot AUTO: the current item's
target in local NED, when it counts as reached (acceptance radius, hold time), what comes
next, and what happens at the end. The mode machine asks it for a velocity while the mode
is a mission mode; it drives the vehicle only through that velocity, as every mode does.

Items: NAV_WAYPOINT, NAV_TAKEOFF, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_LAND,
NAV_RETURN_TO_LAUNCH, NAV_DELAY in the global frames (relative, absolute; terrain frames are
flown as relative over the flat ground), converted to local NED through the scenario's home.
Commands without a position (DO_*, CONDITION_*) and DO_JUMP are run as the flavour runs them
(``mission_commands``): PX4 one by one as the current item, ArduPilot alongside the
navigation command they precede. Rules: CONTRACT.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.kinematics import KinematicState
from sim.sitl.mission_circle import LoiterTurns
from sim.sitl.mission_commands import MissionCommands, apm_is_nav, finite, px4_rejection
from sim.sitl.mission_items import Item
from sim.sitl.mission_protocol import MissionProtocol
from sim.sitl.modes import PX4
from sim.sitl.outputs import Outputs, SimClock
from sim.sitl.params import ParamTable
from sim.sitl.scenario import HomeParams

EARTH_RADIUS_M = 6378137.0
C = mavlink
NAV_CMDS = frozenset(
    {
        C.MAV_CMD_NAV_WAYPOINT,
        C.MAV_CMD_NAV_TAKEOFF,
        C.MAV_CMD_NAV_LOITER_TIME,
        C.MAV_CMD_NAV_LOITER_UNLIM,
        C.MAV_CMD_NAV_LAND,
        C.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        C.MAV_CMD_NAV_DELAY,
    }
)
# Navigation commands flown as a waypoint: ArduPilot's spline waypoint (its curve is not
# modelled, its end point is), PX4's loiter-to-altitude on a multicopter.
AS_WAYPOINT = frozenset({C.MAV_CMD_NAV_SPLINE_WAYPOINT, C.MAV_CMD_NAV_LOITER_TO_ALT})
# ArduPilot's LOITER_TURNS (mission_circle; PX4 refuses it at upload).
FLOWN = NAV_CMDS | AS_WAYPOINT | {C.MAV_CMD_NAV_LOITER_TURNS}
APM_MAX_ADVANCE = 255  # AP_Mission::advance_current_nav_cmd max_loops
# MISSION_CURRENT mission_state (MISSION_STATE enum).
NO_MISSION, NOT_STARTED, ACTIVE, PAUSED, COMPLETE = 1, 2, 3, 4, 5


class MissionFlight:
    """The mission as flown: current item, target, reached rules, end of mission.

    ``rtl_start()`` / ``rtl_velocity(tau)`` are the mode machine's return-to-launch (an
    ArduPilot RTL item flies it inside AUTO); ``request_rtl()`` switches a PX4 vehicle to
    AUTO.RTL (PX4's mission hands an RTL item to the RTL mode).
    """

    def __init__(
        self,
        flavour: str,
        protocol: MissionProtocol,
        state: KinematicState,
        params: ParamTable,
        clock: SimClock,
        out: Outputs,
        home: HomeParams,
    ) -> None:
        self.px4 = flavour == PX4
        self.protocol = protocol
        self.s = state
        self.params = params
        self.clock = clock
        self.out = out
        self.home = home
        self.rtl_start: Callable[[], None] = lambda: None
        self.rtl_velocity: Callable[[float], tuple[float, float, float]] = lambda _t: (0.0, 0.0, 0.0)
        self.request_rtl: Callable[[], None] = lambda: None
        self.active = False  # a mission mode is flying it now
        self.started = False  # it has been flown since the last upload
        self.finished = False
        self.seq = -1
        self.target: tuple[float, float, float] | None = None
        self.reached_us: int | None = None
        self.phase = ""  # "", "land", "rtl"
        self.cmds = MissionCommands(self.px4, state, params, clock, out, self.item_ne)
        self.cmds.target_distance_m = self._target_distance_m
        # ArduPilot: the DO_ / CONDITION_ items run while the current navigation item flies.
        self.pending: list[Item] = []
        self.pending_started = False
        self.rejection: str | None = None  # PX4: the feasibility check refused the mission
        self.circle: LoiterTurns | None = None  # the LOITER_TURNS being flown
        self.resume_seq: int | None = None  # PX4: commands left for the next step
        protocol.on_changed = self.on_store_changed
        protocol.on_set_current = self._on_set_current
        protocol.mission_state = self.mission_state
        protocol.may_clear = lambda: not self.active

    # ------------------------------------------------------------------ state
    @property
    def items(self) -> list[Item]:
        return self.protocol.mission

    @property
    def first_seq(self) -> int:
        return 0 if self.px4 else 1  # ArduPilot's item 0 is home

    def has_mission(self) -> bool:
        if self.rejection is not None:
            return False
        flown = (lambda c: c in FLOWN) if self.px4 else apm_is_nav  # AP: any navigation command
        return any(flown(it.command) for it in self.items[self.first_seq :])

    def starts_with_takeoff(self) -> bool:
        """ArduPilot AP_Mission::starts_with_takeoff_cmd: the first nav command is a take-off."""
        for it in self.items[self.first_seq :]:
            if apm_is_nav(it.command):
                return it.command == C.MAV_CMD_NAV_TAKEOFF
        return False

    def mission_state(self) -> int:
        if not self.items:
            return NO_MISSION
        if self.finished:
            return COMPLETE
        if not self.started:
            return NOT_STARTED
        return ACTIVE if self.active else PAUSED

    def on_store_changed(self, mtype: int) -> None:
        if mtype == 0:
            self.started = self.finished = False
            self.seq = -1
            self.cmds.reset()
            self.rejection = px4_rejection(self.items) if self.px4 else None
            if self.rejection is not None:
                self.out.statustext(C.MAV_SEVERITY_CRITICAL, self.rejection)
                if self.active:  # MissionBase::update_mission: no valid mission
                    self._finish("No valid mission available, loitering")
            elif self.active:
                self._begin(self.protocol.current_seq)

    def _on_set_current(self, seq: int) -> None:
        self.finished = False
        if self.active:
            self._begin(seq)
        else:
            self.seq = -1  # flown from there at the next start

    # ------------------------------------------------------------------ mode entry / exit
    def start(self) -> None:
        """A mission mode was entered: resume the current item (or restart a finished one)."""
        self.active = True
        if self.finished:
            self.finished = False
            self.cmds.reset()  # jump counts, speeds: PX4 resetMissionJumpCounter, AP reset()
            self.protocol.advance(self.first_seq)
        if self.seq < 0 or self.seq != self.protocol.current_seq:
            self._begin(max(self.protocol.current_seq, self.first_seq))

    def stop(self) -> None:
        self.active = False

    def _begin(self, seq: int) -> None:
        items = self.items
        self.pending, self.pending_started = [], False  # AP: the running DO_ item is dropped
        self.resume_seq = None
        # PX4 runs one item per navigator cycle: at most one pass over the mission per step,
        # then on at the next. AP_Mission::advance_current_nav_cmd gives up after 255 items.
        budget = len(items) + 1 if self.px4 else APM_MAX_ADVANCE
        while True:
            found = self.cmds.resolve(items, seq)  # jumps followed and counted
            budget -= 1
            if found is None or (budget < 0 and not self.px4):
                if self.pending:  # AP: the first one is started, never verified (complete())
                    self.cmds.start(self.pending[0])
                self._finish()
                return
            if budget < 0:
                self.resume_seq, self.target = found, (self.s.pos[0], self.s.pos[1], self.s.pos[2])
                return
            seq, it = found, items[found]
            if it.command in FLOWN or (not self.px4 and apm_is_nav(it.command)):
                break
            if self.px4:  # MissionBase: current, issued, reached at once
                self.protocol.advance(seq)
                self.cmds.start(it)
                self._item_reached(seq)
            else:  # AP_Mission: run while the next navigation command flies
                self.pending.append(it)
            seq += 1
        prev = self.target
        self.seq, self.reached_us, self.phase, self.circle = seq, None, "", None
        self.protocol.advance(seq)
        self.cmds.nav_started()
        n, e, d = self.item_ned(it)
        if it.command not in FLOWN:  # an ArduPilot navigation command not modelled
            self.out.event("mission_item_not_flown", seq=seq, command=it.command)
            n, e, d = self.s.pos[0], self.s.pos[1], self.s.pos[2]
        elif it.command == C.MAV_CMD_NAV_DELAY:
            # Holds where the previous item sent it (no position of its own).
            n, e, d = prev if prev is not None else (self.s.pos[0], self.s.pos[1], self.s.pos[2])
            if not self.px4:  # ArduCopter ModeAuto::do_nav_delay
                self.out.statustext(C.MAV_SEVERITY_INFO, f"Delaying {int(max(finite(it.param1), 0.0))} sec")
        elif it.command == C.MAV_CMD_NAV_LOITER_TURNS:
            pr = self.params
            r0, rate = pr["CIRCLE_RADIUS"] / 100.0, pr["CIRCLE_RATE"]
            self.circle = LoiterTurns(it, (n, e, d), self.s.pos, self.s.yaw_rad, r0, rate)
            n, e, d = self.circle.edge  # flown to first, as a waypoint
        elif it.command == C.MAV_CMD_NAV_TAKEOFF:
            n, e = self.s.pos[0], self.s.pos[1]  # straight up, wherever it stands
        elif it.command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.phase = "rtl"
            if self.px4:
                # Re-entering the mission at this item hands over to RTL again.
                self.target = None
                self.request_rtl()
                return
            self.rtl_start()
        elif it.command == C.MAV_CMD_NAV_LAND:
            self.phase = "land"
        self.target = (n, e, d)
        self.started = True

    def _finish(self, text: str = "") -> None:
        self.finished, self.phase = True, ""
        self.pending = []
        self.target = (self.s.pos[0], self.s.pos[1], self.s.pos[2])
        if self.px4:  # MissionBase::setEndOfMissionItems
            if not text:
                text = "Mission finished, landed" if self.s.on_ground else "Mission finished, loitering"
            self.out.statustext(C.MAV_SEVERITY_INFO, text)
        self.out.event("mission_finished", seq=self.seq)

    # ------------------------------------------------------------------ geometry
    def item_ne(self, it: Item) -> tuple[float, float]:
        """An item's latitude/longitude as local north/east (flat earth about the home)."""
        lat, lon = it.lat_lon_deg
        h = self.home
        n = math.radians(lat - h.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon - h.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))
        return n, e

    def item_ned(self, it: Item) -> tuple[float, float, float]:
        """An item's position in local NED (lat/lon 0,0 = here, as for take-off and land)."""
        p = self.s.pos
        if it.x == 0 and it.y == 0:
            n, e = p[0], p[1]
        else:
            n, e = self.item_ne(it)
        if it.frame in (0, 5):  # absolute altitude (AMSL); the ground is at home.alt_m
            d = -(it.z - self.home.alt_m)
        else:  # relative to home (terrain frames: flat ground)
            d = self.s.home_ned[2] - it.z
        return n, e, d

    # ------------------------------------------------------------------ flying
    def velocity(self, tau: float) -> tuple[float, float, float]:
        """The commanded velocity now (and the reached / next-item rules)."""
        st = self.s
        p = st.pos
        if not st.armed:
            return 0.0, 0.0, 0.0
        if self.resume_seq is not None:
            self._begin(self.resume_seq)
        if self.resume_seq is not None and self.target is not None:  # still holding for them
            hn, he, hd = self.target
            return self.cmds.limit(((hn - p[0]) / tau, (he - p[1]) / tau, (hd - p[2]) / tau))
        if self.pending:
            self._run_pending()
        if self.phase == "rtl" and not self.px4:
            v = self.rtl_velocity(tau)
            if st.on_ground and st.flown_since_arm:
                self._reached()
            return v
        if self.target is None:
            self._begin(max(self.protocol.current_seq, self.first_seq))
            if self.target is None:
                return 0.0, 0.0, 0.0
        tn, te, td = self.target
        if self.phase == "land" and not self.finished:
            if st.on_ground and st.flown_since_arm:
                self._reached()
            vn, ve, _ = self.cmds.limit(((tn - p[0]) / tau, (te - p[1]) / tau, 0.0))
            return vn, ve, self.params.land_speed_m_s
        c = self.circle
        if c is not None and not c.to_edge and not self.finished:
            if c.done():
                self._reached()
                return self.velocity(tau)  # the next item, from this step
            speed = self.cmds.speed_xy_m_s or self.params.max_speed_m_s
            return self.cmds.limit(c.velocity(p, tau, speed, self.params.max_accel_m_s2))
        if not self.finished:
            self._check_reached()
        if self.target is None:  # handed over to RTL (PX4): the RTL mode flies from the next step
            return 0.0, 0.0, 0.0
        tn, te, td = self.target
        return self.cmds.limit(((tn - p[0]) / tau, (te - p[1]) / tau, (td - p[2]) / tau))

    def yaw_rate(self) -> float:
        """The yaw rate the mission asks for (CONDITION_YAW, a region of interest), rad/s."""
        return self.cmds.yaw_rate() if self.active and self.s.armed else 0.0

    def _run_pending(self) -> None:
        """AP_Mission::update: start the next DO_ / CONDITION_ item, verify the running one
        (ArduCopter ModeAuto::verify_command, which reports each verified item reached)."""
        while self.pending:
            it = self.pending[0]
            if not self.pending_started:
                self.cmds.start(it)
                self.pending_started = True
            if not self.cmds.done(it):
                return
            self.pending.pop(0)
            self.pending_started = False
            self._item_reached(it.seq)

    def _target_distance_m(self) -> float:
        if self.target is None:
            return math.inf
        return math.hypot(self.target[0] - self.s.pos[0], self.target[1] - self.s.pos[1])

    def _item_reached(self, seq: int) -> None:
        self.protocol.reached(seq)
        self.out.event("mission_item_reached", seq=seq)

    def _check_reached(self) -> None:
        it = self.items[self.seq]
        assert self.target is not None  # step() calls this only with an item begun
        tn, te, td = self.target
        p = self.s.pos
        dxy, dz = math.hypot(tn - p[0], te - p[1]), abs(td - p[2])
        if self.reached_us is None:
            if it.command not in FLOWN or it.command == C.MAV_CMD_NAV_DELAY:
                ok = True  # only the time counts (MissionBlock NAV_CMD_DELAY)
            elif it.command == C.MAV_CMD_NAV_TAKEOFF:
                ok = self._takeoff_reached(it, td, dxy, dz)
            elif self.px4:
                # MissionBase is_mission_item_reached_or_completed: item param2 (if set) or
                # NAV_ACC_RAD horizontally, NAV_MC_ALT_RAD vertically.
                acc = (
                    it.param2
                    if (math.isfinite(it.param2) and it.param2 > 1e-6)
                    else self.params["NAV_ACC_RAD"]
                )
                ok = dxy <= acc and dz <= self.params["NAV_MC_ALT_RAD"]
            else:  # AC_WPNav::reached_wp_destination: within WPNAV_RADIUS
                ok = math.hypot(dxy, dz) <= self.params["WPNAV_RADIUS"] / 100.0
            if not ok:
                return
            if self.circle is not None:  # at the edge: circle from here (verify_circle)
                self.circle.start_circling(self.s.pos)
                return
            self.reached_us = self.clock.t_us
        if it.command == C.MAV_CMD_NAV_LOITER_UNLIM:
            return  # never completes: holds there
        hold_cmds = (C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_LOITER_TIME, C.MAV_CMD_NAV_DELAY)
        hold_s = it.param1 if it.command in hold_cmds else 0.0
        if not math.isfinite(hold_s) or hold_s < 0:
            hold_s = 0.0
        if self.clock.t_us - self.reached_us >= hold_s * 1e6:
            self._reached()

    def _takeoff_reached(self, it: Item, td: float, dxy: float, dz: float) -> bool:
        if self.px4:
            # Only the altitude counts for a multicopter take-off; the acceptance is
            # NAV_MC_ALT_RAD, or half the take-off altitude if that is smaller.
            rad = self.params["NAV_MC_ALT_RAD"]
            alt = self.s.home_ned[2] - td
            if 0 < alt < rad:
                rad = alt / 2
            return self.s.pos[2] < td + rad
        return math.hypot(dxy, dz) <= self.params["WPNAV_RADIUS"] / 100.0

    def _reached(self) -> None:
        seq = self.seq
        self._item_reached(seq)
        if not self.px4:
            self.out.statustext(C.MAV_SEVERITY_INFO, f"Reached command #{seq}")
        self._begin(seq + 1)
