"""MANUAL_CONTROL as the vehicle's RC input: a virtual stick flown in the stick modes, and
the RC-loss failsafe that follows once the stick has been seen and then stops.

PX4 (``MavlinkReceiver::handle_message_manual_control``): pitch = x / 1000, roll = y / 1000,
throttle = z / 500 - 1 (z 0..1000, centre 500), yaw = r / 1000; valid while younger than
COM_RC_LOSS_T (``ManualControlSelector::isInputValid``). ArduPilot
(``GCS_MAVLINK_Copter::handle_manual_control_axes``): RC overrides of roll (y), pitch (x),
throttle (z, 0..1000) and yaw (r); radio failsafe after 1 s without an override frame
(``Copter::read_radio``, FS_RADIO_RC_OVERRIDE_TIMEOUT_MS). What each mode flies and the
failsafe rules, with their sources: sim/sitl/CONTRACT.md "Manual control and RC loss".
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.attitude_target import AttitudeTarget
from sim.sitl.modes import Behaviour, FlavourMode

# Modes whose sticks command a velocity (position hold when centred), and those whose
# sticks only command the climb rate here.
PX4_POSITION_STICK = frozenset({FlavourMode.POSCTL})
PX4_ALTITUDE_STICK = frozenset({FlavourMode.ALTCTL, FlavourMode.MANUAL, FlavourMode.STABILIZED})
APM_POSITION_STICK = frozenset({FlavourMode.LOITER, FlavourMode.POSHOLD})
APM_ALTITUDE_STICK = frozenset({FlavourMode.ALT_HOLD, FlavourMode.STABILIZE})
STICK_MODES = PX4_POSITION_STICK | PX4_ALTITUDE_STICK | APM_POSITION_STICK | APM_ALTITUDE_STICK
ALTITUDE_STICK = PX4_ALTITUDE_STICK | APM_ALTITUDE_STICK
# ArduCopter ANGLE_MAX's default (cdeg), for a vehicle model without the parameter.
APM_ANGLE_MAX_CDEG = 3000.0
# ArduCopter config.h FS_RADIO_RC_OVERRIDE_TIMEOUT_MS: radio failsafe after this without an
# RC override frame (MANUAL_CONTROL arrives as overrides).
APM_OVERRIDE_TIMEOUT_S = 1.0
# PX4 COM_RCL_EXCEPT bits (commander_params.yaml; Failsafe::isFailsafeIgnored).
RCL_EXCEPT_MISSION, RCL_EXCEPT_AUTO, RCL_EXCEPT_OFFBOARD = 1, 2, 4
# ArduCopter FS_OPTIONS bits (Parameters.cpp, FailsafeOption).
FS_OPT_RC_CONTINUE_AUTO, FS_OPT_RC_CONTINUE_GUIDED, FS_OPT_CONTINUE_LANDING = 1, 4, 8
_BRAKE_DONE_M_S = 0.05
# PX4's "auto modes" of COM_RCL_EXCEPT bit 1: Hold, Takeoff, Land, RTL, Orbit (...).
_AUTO_BEHAVIOURS = (Behaviour.HOLD, Behaviour.TAKEOFF, Behaviour.LAND, Behaviour.RTL, Behaviour.ORBIT)


class ManualControl:
    """The newest stick input and the RC-loss rule; the mode machine asks it what to fly."""

    def __init__(self, flavour: str, machine) -> None:
        self.px4 = flavour == "px4"
        self.m = machine
        self.last_us: int | None = None
        # Normalised sticks: forward, right, up (-1..1; ArduPilot's throttle kept as 0..1000
        # in ``throttle_raw``), yaw (-1..1).
        self.forward = self.right = self.up = self.yaw = 0.0
        self.throttle_raw = 500.0
        self.failsafe = False  # the loss episode already triggered its action
        self.lost_at_arming = False
        self._was_armed = False
        self._delayed: FlavourMode | None = None
        self._delay_until_us = 0
        self.hold_ne: tuple[float, float] | None = None
        self.hold_d: float | None = None

    # ------------------------------------------------------------------ input
    def handle(self, msg) -> bool:
        """Take one MANUAL_CONTROL; False when it is not for us or out of range."""
        if msg.target not in (0, 1):
            return False
        x, y, z, r = msg.x, msg.y, msg.z, msg.r
        # PX4 drops an axis outside its range (math::isInRange; INT16_MAX marks an unused
        # axis); the SITL needs all four, so such a message is dropped whole.
        if not (abs(x) <= 1000 and abs(y) <= 1000 and 0 <= z <= 1000 and abs(r) <= 1000):
            return False
        self.up = z / 500.0 - 1.0
        self.throttle_raw = float(z)
        self.forward, self.right, self.yaw = x / 1000.0, y / 1000.0, r / 1000.0
        regained = self.last_us is not None and not self.valid
        self.last_us = self.m.clock.t_us
        if regained and self.failsafe and not self.px4:
            self.m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
        if regained:
            self.m.out.event("rc_regained")
        return True

    @property
    def timeout_s(self) -> float:
        return self.m.params["COM_RC_LOSS_T"] if self.px4 else APM_OVERRIDE_TIMEOUT_S

    @property
    def seen(self) -> bool:
        return self.last_us is not None

    @property
    def valid(self) -> bool:
        """Stick input younger than the loss timeout."""
        last = self.last_us
        return last is not None and self.m.clock.t_us < last + self.timeout_s * 1e6

    # ------------------------------------------------------------------ what the sticks fly
    def flies(self, mode: FlavourMode) -> bool:
        return mode in STICK_MODES and self.valid

    def velocity(self, mode: FlavourMode, tau: float) -> tuple[float, float, float]:
        """Velocity target of the stick modes: deflection times the flavour's maximum speeds;
        a centred horizontal stick brakes, then holds where it stopped (position modes
        only), a centred throttle holds the altitude."""
        st = self.m.s
        pr = self.m.params
        p, v = st.pos, st.vel
        position_mode = mode in PX4_POSITION_STICK or mode in APM_POSITION_STICK
        if self.px4:
            vmax = pr["MPC_VEL_MANUAL"]
            up = self.up
            climb = up * (pr["MPC_Z_VEL_MAX_UP"] if up > 0 else pr["MPC_Z_VEL_MAX_DN"])
        else:
            vmax = pr["LOIT_SPEED"] / 100.0
            climb = self._apm_climb_rate_m_s()
        vn = ve = 0.0
        if position_mode and (self.forward or self.right):
            c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
            f, r = self.forward * vmax, self.right * vmax
            vn, ve = f * c - r * s, f * s + r * c
            self.hold_ne = None
        elif position_mode:
            if self.hold_ne is None and math.hypot(v[0], v[1]) < _BRAKE_DONE_M_S:
                self.hold_ne = (p[0], p[1])
            if self.hold_ne is not None:
                vn, ve = (self.hold_ne[0] - p[0]) / tau, (self.hold_ne[1] - p[1]) / tau
        else:
            self.hold_ne = None  # altitude modes: level, no position hold
        if climb:
            vd = -climb
            self.hold_d = None
        else:
            if self.hold_d is None:
                self.hold_d = p[2]
            vd = (self.hold_d - p[2]) / tau
        return vn, ve, vd

    def attitude(self, mode: FlavourMode) -> AttitudeTarget | None:
        """The altitude modes on the multicopter model: roll/pitch stick -> tilt up to
        MPC_MAN_TILT_MAX (PX4) / ANGLE_MAX (ArduPilot), the stick's length limited to 1;
        the throttle a climb rate. None for the position modes and for ideal_lag, whose
        velocity lag (no drag) keeps the zero horizontal velocity target instead."""
        m = self.m
        if mode not in ALTITUDE_STICK or m.scenario.vehicle.model != "multicopter":
            return None
        pr = m.params
        if self.px4:
            max_tilt = math.radians(pr["MPC_MAN_TILT_MAX"])
            up = self.up
            climb = up * (pr["MPC_Z_VEL_MAX_UP"] if up > 0 else pr["MPC_Z_VEL_MAX_DN"])
        else:
            cdeg = pr["ANGLE_MAX"] if "ANGLE_MAX" in pr else APM_ANGLE_MAX_CDEG
            max_tilt = math.radians(cdeg / 100.0)
            climb = self._apm_climb_rate_m_s()
        f, r = self.forward, self.right
        n = math.hypot(f, r)
        if n > 1.0:
            f, r = f / n, r / n
        pitch, roll = -f * max_tilt, r * max_tilt  # forward stick: nose down
        yaw = m.s.yaw_rad
        # Body -z of R = Rz(yaw) Ry(pitch) Rx(roll), in NED.
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        d = (-(cy * sp * cr + sy * sr), -(sy * sp * cr - cy * sr), -(cp * cr))
        return AttitudeTarget(d, yaw, None, climb, m.clock.t_us)

    def _apm_climb_rate_m_s(self) -> float:
        """Copter::get_pilot_desired_climb_rate: THR_DZ around mid stick (500), PILOT_SPEED_UP
        above it, PILOT_SPEED_DN (0: PILOT_SPEED_UP) below it; cm/s -> m/s."""
        pr = self.m.params
        thr = min(max(self.throttle_raw, 0.0), 1000.0)
        dz = min(max(pr["THR_DZ"], 0.0), 400.0)
        top, bottom = 500.0 + dz, 500.0 - dz
        up = pr["PILOT_SPEED_UP"]
        dn = pr["PILOT_SPEED_DN"] or up
        if thr < bottom:
            return dn * (thr - bottom) / bottom / 100.0
        if thr > top:
            return up * (thr - top) / (1000.0 - top) / 100.0
        return 0.0

    def yaw_rate(self) -> float:
        """PX4: yaw stick times MPC_MAN_Y_MAX (positive r: yaw clockwise seen from above, the
        sign PX4's yaw setpoint has). ArduPilot: not modelled (0)."""
        if not self.px4:
            return 0.0
        return self.yaw * math.radians(self.m.params["MPC_MAN_Y_MAX"])

    def reset_holds(self) -> None:
        self.hold_ne = None
        self.hold_d = None

    # ------------------------------------------------------------------ RC loss
    def tick(self) -> None:
        """The RC-loss rule, every step."""
        st = self.m.s
        lost = self.seen and not self.valid
        if st.armed and not self._was_armed:
            self.lost_at_arming = lost  # PX4 Failsafe::updateArmingState
        self._was_armed = st.armed
        if not lost:
            self.failsafe = False
            self._delayed = None
            return
        if self._delayed is not None and self.m.mode is not FlavourMode.AUTO_LOITER:
            self._delayed = None  # the user switched modes during the delay (takeover)
        if self._delayed is not None and self.m.clock.t_us >= self._delay_until_us:
            mode, self._delayed = self._delayed, None
            self.m.set_mode(mode, "rc_loss")
        if self.failsafe or not st.armed:
            return
        if self.px4:
            self._px4_loss()
        else:
            self._apm_loss()

    def _px4_loss(self) -> None:
        """Failsafe::checkStateAndMode: NAV_RCL_ACT unless COM_RCL_EXCEPT excepts the mode or
        the RC was already lost at arming; FailsafeBase holds for COM_FAIL_ACT_T first."""
        m = self.m
        if self.lost_at_arming or self._excepted(m.mode):
            return
        if m.blind_descent() is not None:
            return  # a Descend failsafe is in force: it outranks every RC-loss action
        self.failsafe = True
        act = int(m.params["NAV_RCL_ACT"])
        m.out.event("rc_loss_failsafe", action=act, timeout_s=self.timeout_s)
        if act == 0:
            return
        if act in (1, 7):
            target = FlavourMode.AUTO_LOITER
        elif act == 2:
            target = FlavourMode.AUTO_RTL
        elif act == 3:
            target = FlavourMode.AUTO_LAND
        else:  # 5 Terminate, 6 Disarm: motors off (flight termination is not modelled apart)
            m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated")
            m.disarm("rc_loss")
            return
        delay_s = m.params["COM_FAIL_ACT_T"]
        if target is not FlavourMode.AUTO_LOITER and delay_s > 0.1 and act != 7:
            text = f"Failsafe activated: entering Hold for {round(delay_s)} seconds"
            m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, text)
            m.set_mode(FlavourMode.AUTO_LOITER, "rc_loss")
            self._delayed = target
            self._delay_until_us = m.clock.t_us + int(round(delay_s * 1e6))
            return
        if act != 7:
            m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        m.set_mode(target, "rc_loss")

    def _excepted(self, mode: FlavourMode) -> bool:
        bits = int(self.m.params["COM_RCL_EXCEPT"])
        if mode is FlavourMode.AUTO_MISSION:
            return bool(bits & RCL_EXCEPT_MISSION)
        if mode is FlavourMode.OFFBOARD:
            return bool(bits & RCL_EXCEPT_OFFBOARD)
        if mode.behaviour in _AUTO_BEHAVIOURS:
            return mode not in STICK_MODES and bool(bits & RCL_EXCEPT_AUTO)
        return False

    def apm_radio_failsafe(self, timeout_s: float) -> None:
        """The radio failsafe raised by another input than the stick (SIM_RC_FAIL)."""
        self._apm_loss(timeout_s)

    def _apm_loss(self, timeout_s: float | None = None) -> None:
        """Copter::failsafe_radio_on_event: FS_THR_ENABLE's action, or disarm when landed,
        or continue where FS_OPTIONS says so."""
        m = self.m
        st = m.s
        fs = int(m.params["FS_THR_ENABLE"])
        if fs == 0:
            return
        self.failsafe = True
        opts = int(m.params["FS_OPTIONS"])
        m.out.event("radio_failsafe", action=fs, timeout_s=self.timeout_s if timeout_s is None else timeout_s)
        landing = m.behaviour is Behaviour.LAND or (m.behaviour is Behaviour.RTL and m.rtl_phase == "land")
        if st.on_ground:
            m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe - Disarming")
            m.disarm("radio_failsafe")
            return
        if landing and opts & FS_OPT_CONTINUE_LANDING:
            m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe - Continuing Landing")
            return
        if m.mode is FlavourMode.AUTO and opts & FS_OPT_RC_CONTINUE_AUTO:
            m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe - Continuing Auto")
            return
        if m.mode is FlavourMode.GUIDED and opts & FS_OPT_RC_CONTINUE_GUIDED:
            m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe - Continuing Guided Mode")
            return
        m.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe")
        if fs == 3:
            target = FlavourMode.LAND
        elif fs == 7:
            target = FlavourMode.BRAKE  # BRAKE_LAND: brake (then land, not modelled)
        else:  # 1, 2 RTL; 4, 5 SmartRTL (flown as RTL here); 6 DO_LAND_START or RTL
            target = FlavourMode.RTL
        m.set_mode(target, "radio_failsafe")
