"""The mode machine: flight mode, arming, take-off, setpoints, and the timing rules that
move between them (offboard loss, GUIDED timeout, auto-disarm), all in sim time.

It also says what each mode flies (``velocity_target``, ``yaw_rate_command``); the
kinematics fly it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl import modes as M
from sim.sitl.attitude_target import AttitudeTarget, levelled
from sim.sitl.kinematics import KinematicState
from sim.sitl.manual_control import ManualControl
from sim.sitl.mission_flight import MissionFlight
from sim.sitl.modes import Behaviour, FlavourMode
from sim.sitl.outputs import Outputs, SimClock
from sim.sitl.params import ParamTable
from sim.sitl.scenario import Scenario

# MAV_RESULT
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

_STEERED = (Behaviour.OFFBOARD, Behaviour.GUIDED)


@dataclass
class Setpoint:
    """An offboard / guided target in local NED; None = axis not commanded."""

    pos: tuple[float | None, ...]  # (n, e, d)
    vel: tuple[float | None, ...]  # (vn, ve, vd)
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    t_us: int

    @property
    def has_velocity(self) -> bool:
        return any(v is not None for v in self.vel) and all(p is None for p in self.pos)


class ModeMachine:
    def __init__(
        self,
        flavour: str,
        scenario: Scenario,
        state: KinematicState,
        params: ParamTable,
        clock: SimClock,
        out: Outputs,
        battery_pct: Callable[[], float],
    ) -> None:
        self.flavour = flavour
        self.px4 = flavour == M.PX4
        self.scenario = scenario
        self.s = state
        self.params = params
        self.clock = clock
        self.out = out
        self._battery_pct = battery_pct
        self.mode: FlavourMode = M.boot_mode(flavour)
        self.hold_ned = list(state.pos)
        # Entering a hold: brake to a stop first, then hold where it stopped (PX4 Hold,
        # ArduPilot BRAKE/LOITER, GUIDED after a timeout) rather than fly back.
        self.braking = False
        self.land_ne = (state.pos[0], state.pos[1])
        self.rtl_phase = "climb"
        # Where RTL goes (north, east), chosen when it starts: home, or a rally point
        # closer than home (the autopilot sets the chooser).
        self.rtl_destination: Callable[[], tuple[float, float]] = lambda: state.home_ned[:2]
        self.rtl_ne = state.home_ned[:2]
        self.follow: Any = None  # follow_target.FollowTarget / ap_follow.ApFollow (import this)
        # DO_ORBIT: centre (n, e), down, radius (m, > 0 clockwise), tangential speed (m/s).
        self.orbit: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 1.0, 1.0)
        self.takeoff_target_d: float | None = None
        self.takeoff_ne = (state.pos[0], state.pos[1])
        self.guided_takeoff = False
        self.setpoint: Setpoint | None = None
        # SET_ATTITUDE_TARGET in force (replaces the setpoint; either clears the other).
        self.attitude: AttitudeTarget | None = None
        self.last_sp_us: int | None = None
        self.guided_timed_out = False
        # The mission flown in AUTO.MISSION / AUTO (set by the autopilot; None: no missions).
        self.mission: MissionFlight | None = None
        # Called when the vehicle arms (the telemetry sends HOME_POSITION).
        self.on_armed: Callable[[], None] = lambda: None
        # MANUAL_CONTROL: the virtual stick and the RC-loss rule.
        self.manual = ManualControl(flavour, self)
        # The estimator's position (failure injection) and the blind descent without it.
        self.position_valid: Callable[[], bool] = lambda: True
        self.blind_descent: Callable[[], AttitudeTarget | None] = lambda: None

    @property
    def behaviour(self) -> Behaviour:
        return self.mode.behaviour

    @property
    def ready_to_arm(self) -> bool:
        return (
            self.clock.t_s >= self.scenario.vehicle.prearm_delay_s
            and not self.scenario.faults.deny_arming
            and self._battery_pct() > self.scenario.battery.critical_pct
        )

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: FlavourMode, cause: str) -> None:
        if mode == self.mode:
            return
        old = self.mode
        self.mode = mode
        beh = mode.behaviour
        st = self.s
        self.hold_ned = list(st.pos)
        self.braking = st.in_air
        self.manual.reset_holds()
        if self.mission is not None and old.behaviour is Behaviour.MISSION:
            self.mission.stop()
        if self.mission is not None and beh is Behaviour.MISSION:
            self.mission.start()
        if beh is Behaviour.LAND:
            self.land_ne = (st.pos[0], st.pos[1])
        elif beh is Behaviour.RTL:
            self.rtl_phase = "climb"
            self.rtl_ne = self.rtl_destination()
        if self.follow is not None:  # entering or leaving a follow mode
            self.follow.mode_changed(old.behaviour is Behaviour.FOLLOW, beh is Behaviour.FOLLOW)
        self.guided_takeoff = self.guided_takeoff and mode is FlavourMode.GUIDED
        if beh is not Behaviour.TAKEOFF and not self.guided_takeoff:
            self.takeoff_target_d = None
        if beh is Behaviour.GUIDED:
            # Entering GUIDED: hold here until a target arrives.
            self.setpoint = None
            self.attitude = None
            self.guided_timed_out = False
        self.out.event("mode_change", **{"from": old.label, "to": mode.label, "cause": cause})
        self.out.statustext(mavlink.MAV_SEVERITY_INFO, f"Mode {mode.label}")

    def request_mode(self, mode: FlavourMode | None) -> int:
        """A mode change asked for by the client; returns the MAV_RESULT. PX4 (Commander.cpp,
        DO_SET_MODE): a mode it cannot enter now is TEMPORARILY_REJECTED (the manual modes
        need manual control: a MANUAL_CONTROL stream younger than COM_RC_LOSS_T; a mission
        needs a mission; OFFBOARD needs the offboard signal). ArduPilot (GCS_Common.cpp
        GCS_MAVLINK::_set_mode_common): any mode not entered, an unknown one too, is FAILED."""
        if mode is None:
            return DENIED if self.px4 else FAILED
        refused = TEMP_REJECTED if self.px4 else FAILED
        beh = mode.behaviour
        if beh in _STEERED and self.scenario.faults.refuse_offboard:
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"{mode.label} refused")
            return refused
        if beh is Behaviour.OFFBOARD and not self.offboard_signal_ok():
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Offboard refused: no recent setpoint")
            return TEMP_REJECTED
        if self.px4 and mode in M.PX4_MANUAL_CONTROL_MODES and not self.manual.valid:
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"{mode.label} refused: no manual control")
            return TEMP_REJECTED
        if beh is Behaviour.MISSION and not self._mission_startable():
            return refused
        if beh is Behaviour.FOLLOW and self.follow is not None and not self.follow.enterable():
            return refused
        if not self.position_valid() and mode not in M.PX4_NO_POSITION_MODES:
            return refused  # the mode cannot run without a position (mode_requirements)
        if mode is FlavourMode.AUTO_TAKEOFF:
            # Allowed while disarmed too (PX4 UserModeIntention::change); it flies once armed.
            self.start_takeoff(self.params["MIS_TAKEOFF_ALT"])
            return ACCEPTED
        self.set_mode(mode, "command")
        return ACCEPTED

    def _mission_startable(self) -> bool:
        """PX4: AUTO.MISSION needs a mission (mode_requirements.cpp mode_req_mission);
        ArduPilot ModeAuto::init: more than home, and a take-off first when armed on the
        ground ("Auto: Missing Takeoff Cmd")."""
        fl = self.mission
        if fl is None or not fl.has_mission():
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Mission refused: no mission")
            return False
        st = self.s
        if not self.px4 and st.armed and st.on_ground and not fl.starts_with_takeoff():
            self.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Auto: Missing Takeoff Cmd")
            return False
        return True

    def reposition(self, target: tuple[float, float, float]) -> int:
        """DO_REPOSITION: PX4 Hold flying to the point (Navigator, armed only); ArduPilot
        GUIDED with it as the position target."""
        if self.px4:
            res = self.request_mode(FlavourMode.AUTO_LOITER)
            if res == ACCEPTED and self.s.armed and self.s.in_air:
                self.hold_ned, self.braking = list(target), False
            return res
        if self.mode is not FlavourMode.GUIDED:
            res = self.request_mode(FlavourMode.GUIDED)
            if res != ACCEPTED:
                return FAILED
        self.accept_setpoint(Setpoint(target, (None, None, None), None, None, self.clock.t_us))
        return ACCEPTED

    def offboard_signal_ok(self) -> bool:
        """PX4 offboardCheck.cpp: the offboard signal is there while the newest setpoint is
        younger than COM_OF_LOSS_T (no rate requirement). Gates OFFBOARD entry, arming in
        OFFBOARD and the offboard-loss failsafe alike."""
        last = self.last_sp_us
        return last is not None and self.clock.t_us < last + self.params["COM_OF_LOSS_T"] * 1e6

    def start_takeoff(self, alt_m: float) -> None:
        st = self.s
        self.takeoff_target_d = st.home_ned[2] - alt_m
        if self.px4 and self.takeoff_target_d > st.pos[2]:
            # PX4 navigator: "Already higher than takeoff altitude (not descending)".
            self.takeoff_target_d = st.pos[2]
            self.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Already higher than takeoff altitude")
        self.takeoff_ne = (st.pos[0], st.pos[1])
        if self.px4:
            self.set_mode(FlavourMode.AUTO_TAKEOFF, "takeoff")
        else:
            self.guided_takeoff = True
            self.setpoint = None
        self.out.event("takeoff", alt_m=alt_m)

    def accept_attitude(self, at: AttitudeTarget) -> None:
        """An attitude target: counts as the offboard signal, as a setpoint does."""
        self.accept_setpoint(None, at.t_us)
        self.attitude = at

    def attitude_command(self) -> AttitudeTarget | None:
        """The attitude target the vehicle flies now (OFFBOARD / GUIDED), if any; ArduPilot
        levels it and stops climbing after GUID_TIMEOUT (ModeGuided::angle_control_run)."""
        if self.manual.flies(self.mode):
            return self.manual.attitude(self.mode)
        at = None if self.attitude is None else self.attitude.now(self.clock.t_us)
        if at is None or self.behaviour not in _STEERED:
            return self.blind_descent()
        if not self.px4 and self.clock.t_us - at.t_us > self.params["GUID_TIMEOUT"] * 1e6:
            if not self.guided_timed_out:
                self.guided_timed_out = True
                timeout_s = self.params["GUID_TIMEOUT"]
                self.out.event("guided_timeout", last_setpoint_t_s=at.t_us * 1e-6, timeout_s=timeout_s)
            return levelled(at)
        return at

    def accept_setpoint(self, sp: Setpoint | None, t_us: int | None = None) -> None:
        self.attitude = None
        self.setpoint = sp
        self.last_sp_us = sp.t_us if sp is not None else t_us
        self.guided_timed_out = False
        if not self.px4 and self.guided_takeoff:
            self.guided_takeoff = False  # ArduPilot: a new target ends the guided take-off
            self.takeoff_target_d = None

    # ------------------------------------------------------------------ arming
    def arm(self) -> int:
        """An arm request; returns the MAV_RESULT."""
        st = self.s
        if st.armed:
            return ACCEPTED
        # PX4 Commander: every refused arm (TRANSITION_DENIED) is TEMPORARILY_REJECTED;
        # ArduPilot GCS_MAVLINK::handle_command_component_arm_disarm: FAILED.
        if self.scenario.faults.deny_arming:
            self.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Preflight Fail: arming denied (fault)")
            return TEMP_REJECTED if self.px4 else FAILED
        if not self.ready_to_arm:
            # ArduPilot: any AP_Arming::arm() refusal is FAILED (GCS_Common.cpp).
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Arming denied: not ready (estimator)")
            return TEMP_REJECTED if self.px4 else FAILED
        if not self._mode_armable():
            if self.behaviour is not Behaviour.OFFBOARD:
                self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"Arming denied in {self.mode.label}")
            return TEMP_REJECTED if self.px4 else FAILED
        st.armed = True
        st.flown_since_arm = False
        st.ground_since_us = self.clock.t_us
        # Home is where the vehicle arms, as on PX4 and ArduPilot: RTL returns there.
        st.home_ned = (st.pos[0], st.pos[1], st.home_ned[2])
        self.on_armed()
        self.out.event("armed")
        self.out.statustext(mavlink.MAV_SEVERITY_INFO, "Armed")
        return ACCEPTED

    def _mode_armable(self) -> bool:
        beh = self.behaviour
        if beh in (Behaviour.LAND, Behaviour.RTL) or self.mode is FlavourMode.AUTO:
            return False  # ArduPilot ModeAuto::allows_arming: not without AUTO_OPTIONS
        if self.mode is FlavourMode.AUTO_MISSION:
            return self.mission is not None and self.mission.has_mission()
        return beh is not Behaviour.OFFBOARD or self.offboard_signal_ok()

    @property
    def can_arm(self) -> bool:
        """Arming would be accepted now, in the current mode (PX4's can_arm_mode_flags)."""
        return self.ready_to_arm and self._mode_armable()

    def disarm_request(self, force: float) -> int:
        if not self.s.armed:
            return ACCEPTED
        if self.s.in_air and force != 21196.0:
            return TEMP_REJECTED if self.px4 else FAILED  # PX4: "Disarming denied: not landed"
        self.disarm("command")
        return ACCEPTED

    def disarm(self, cause: str) -> None:
        self.s.armed = False
        self.out.event("disarmed", cause=cause)
        self.out.statustext(mavlink.MAV_SEVERITY_INFO, f"Disarmed ({cause})")

    # ------------------------------------------------------------------ timing rules
    def timing_rules(self) -> None:
        self.manual.tick()
        t_us = self.clock.t_us
        beh = self.behaviour
        if beh is Behaviour.OFFBOARD:
            if not self.offboard_signal_ok():
                self.out.event(
                    "offboard_loss_failsafe",
                    last_setpoint_t_s=None if self.last_sp_us is None else self.last_sp_us * 1e-6,
                    timeout_s=self.params["COM_OF_LOSS_T"],
                )
                self.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: offboard lost, holding")
                self.set_mode(FlavourMode.AUTO_LOITER, "offboard_loss")
        elif (
            beh is Behaviour.GUIDED
            and self.setpoint is not None
            and self.setpoint.has_velocity
            and not self.guided_timed_out
        ):
            if t_us - self.setpoint.t_us > self.params["GUID_TIMEOUT"] * 1e6:
                self.guided_timed_out = True
                self.hold_ned = list(self.s.pos)
                self.braking = True
                self.out.event(
                    "guided_timeout",
                    last_setpoint_t_s=self.setpoint.t_us * 1e-6,
                    timeout_s=self.params["GUID_TIMEOUT"],
                )
                self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Guided velocity timeout: stopping")
        # Auto-disarm on the ground.
        st = self.s
        if st.armed and st.on_ground:
            if self.px4:
                delay = self.params["COM_DISARM_LAND" if st.flown_since_arm else "COM_DISARM_PRFLT"]
            else:
                delay = 1.0 if (st.flown_since_arm and beh is Behaviour.LAND) else self.params["DISARM_DELAY"]
            if delay > 0 and t_us - st.ground_since_us > delay * 1e6:
                self.out.event("auto_disarm", after_s=delay)
                self.disarm("auto")

    # ------------------------------------------------------------------ what each mode flies
    def velocity_target(self) -> tuple[float, float, float]:
        """Commanded NED velocity of the active mode, before limits."""
        beh = self.behaviour
        pr = self.params
        tau = pr.position_tau_s
        st = self.s
        p = st.pos
        if beh is Behaviour.TAKEOFF or (beh is Behaviour.GUIDED and self.guided_takeoff):
            tn, te = self.takeoff_ne
            td = self.takeoff_target_d
            if td is None:
                td = p[2]
            vd = (td - p[2]) / tau
            vd = max(-pr.takeoff_speed_m_s, min(vd, pr.max_descent_m_s))
            if abs(td - p[2]) < 0.1:
                self.out.event("takeoff_complete", alt_m=-td)
                if self.px4:
                    self.set_mode(FlavourMode.AUTO_LOITER, "takeoff_complete")
                else:
                    self.guided_takeoff = False
                    self.setpoint = Setpoint((tn, te, td), (None, None, None), None, None, self.clock.t_us)
                self.hold_ned = [tn, te, td]
                self.braking = False
            return ((tn - p[0]) / tau, (te - p[1]) / tau, vd)
        if beh is Behaviour.LAND:
            ln, le = self.land_ne
            return ((ln - p[0]) / tau, (le - p[1]) / tau, pr.land_speed_m_s)
        if beh is Behaviour.RTL:
            return self.rtl_target(tau)
        if beh is Behaviour.MISSION and self.mission is not None:
            return self.mission.velocity(tau)
        if beh is Behaviour.ORBIT:
            return self._orbit_velocity(tau)
        if beh is Behaviour.FOLLOW and self.follow is not None:
            return self.follow.velocity(tau)
        if (
            beh in _STEERED
            and self.setpoint is not None
            and not (beh is Behaviour.GUIDED and self.guided_timed_out)
        ):
            sp = self.setpoint
            v = [0.0, 0.0, 0.0]
            for i in range(3):
                pi, vi = sp.pos[i], sp.vel[i]
                if pi is not None:
                    v[i] = (pi - p[i]) / tau + (vi or 0.0)
                elif vi is not None:
                    v[i] = vi
            return v[0], v[1], v[2]
        if self.manual.flies(self.mode):
            return self.manual.velocity(self.mode, tau)
        if self.braking:
            v = st.vel
            if v[0] * v[0] + v[1] * v[1] + v[2] * v[2] > 0.05**2:
                return 0.0, 0.0, 0.0
            self.braking = False
            self.hold_ned = list(p)
        h = self.hold_ned
        return ((h[0] - p[0]) / tau, (h[1] - p[1]) / tau, (h[2] - p[2]) / tau)

    def start_orbit(self, orbit: tuple[float, float, float, float, float]) -> int:
        """PX4 Commander DO_ORBIT: NAVIGATION_STATE_ORBIT (in the air only here)."""
        if not (self.s.armed and self.s.in_air):
            return TEMP_REJECTED
        self.orbit = orbit
        self.set_mode(FlavourMode.ORBIT, "command")
        return ACCEPTED

    def _orbit_velocity(self, tau: float) -> tuple[float, float, float]:
        """Tangential speed along the circle plus a P-correction onto its radius; the speed
        is kept within the centripetal acceleration the vehicle can give (v^2 / r <= a)."""
        cn, ce, d, r, v = self.orbit
        p = self.s.pos
        dn, de = p[0] - cn, p[1] - ce
        dist = math.hypot(dn, de)
        un, ue = (dn / dist, de / dist) if dist > 1e-3 else (1.0, 0.0)
        rad = abs(r)
        v = min(abs(v), math.sqrt(self.params.max_accel_m_s2 * rad)) * (1.0 if r > 0 else -1.0)
        # Clockwise seen from above (north towards east) for a positive radius.
        tn, te = -ue * v, un * v
        k = (rad - dist) / tau
        return tn + un * k, te + ue * k, (d - p[2]) / tau

    def rtl_start(self) -> None:
        """An RTL flown inside another mode (ArduPilot's mission RTL item): climb first."""
        self.rtl_phase = "climb"
        self.rtl_ne = self.rtl_destination()
        self.hold_ned = list(self.s.pos)

    def rtl_target(self, tau: float) -> tuple[float, float, float]:
        """Climb to the return altitude, fly home, land there."""
        st = self.s
        p = st.pos
        (hn, he), hd = self.rtl_ne, st.home_ned[2]
        rtl_d = hd - self.params.rtl_alt_m
        if self.rtl_phase == "climb":
            if p[2] <= rtl_d + 0.1 or st.on_ground and not st.armed:
                self.rtl_phase = "return"
                self.hold_ned[2] = min(p[2], rtl_d)
            return (
                (self.hold_ned[0] - p[0]) / tau,
                (self.hold_ned[1] - p[1]) / tau,
                max(-self.params.max_climb_m_s, (rtl_d - p[2]) / tau),
            )
        if self.rtl_phase == "return":
            dn, de = hn - p[0], he - p[1]
            if math.hypot(dn, de) < 0.3:
                self.rtl_phase = "land"
                self.land_ne = (hn, he)
            return (dn / tau, de / tau, (self.hold_ned[2] - p[2]) / tau)
        return ((hn - p[0]) / tau, (he - p[1]) / tau, self.params.land_speed_m_s)

    def yaw_rate_command(self) -> float:
        """Yaw rate the active setpoint asks for (before the rate limit), rad/s."""
        sp = self.setpoint
        if self.manual.flies(self.mode):
            return self.manual.yaw_rate()
        at = self.attitude_command()
        if at is not None:
            return ((at.yaw_rad - self.s.yaw_rad + math.pi) % (2 * math.pi) - math.pi) / 0.3
        if self.guided_timed_out and self.behaviour is Behaviour.GUIDED:
            return 0.0  # ArduCopter velaccel_control_run: rate yaw goes to HOLD on the timeout
        if self.behaviour in _STEERED and sp is not None:
            if sp.yaw_rad is not None:
                err = (sp.yaw_rad - self.s.yaw_rad + math.pi) % (2 * math.pi) - math.pi
                return err / 0.3
            if sp.yaw_rate_rad_s is not None:
                return sp.yaw_rate_rad_s
        auto = {Behaviour.MISSION: self.mission, Behaviour.FOLLOW: self.follow}.get(self.behaviour)
        return 0.0 if auto is None else auto.yaw_rate()  # CONDITION_YAW, ROI; FOLL_YAW_BEHAVE

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.s.on_ground:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        beh = self.behaviour
        if beh is Behaviour.TAKEOFF or self.guided_takeoff:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if beh is Behaviour.LAND or (beh is Behaviour.RTL and self.rtl_phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR
