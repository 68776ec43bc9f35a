"""MAV_CMD_INJECT_FAILURE beyond the GPS (PX4): the battery, the motors, the barometer and the
magnetometer answered as the PX4 v1.14 module that handles each unit answers, and what the
vehicle then does as far as this SITL's models go.

Battery (``BatterySimulator::updateCommands``): off forces the pack's voltage to empty, so the
remaining charge reads 0 and the battery warning is EMERGENCY; the commander's failsafe then
acts on COM_LOW_BAT_ACT (``Failsafe::fromBatteryWarningActParam``: 0 warn only, 1 Return,
2 / 3 Land), after a Hold of COM_FAIL_ACT_T. Motors (``FailureInjector::update``): accepted,
but v1.14 only alters the ESC reports its failure detector reads, which this SITL (no ESC
telemetry) does not have: the motor keeps turning. Barometer and magnetometer
(``SimulatorMavlink::check_failure_injections``): accepted; this SITL streams neither and its
estimator does not use them. RC and MAVLink signals: no PX4 module acts on them. Sources and
deviations: sim/sitl/CONTRACT.md "Failure injection: other units".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.modes import FlavourMode

if TYPE_CHECKING:
    from sim.sitl.battery import BatteryModel
    from sim.sitl.mode_machine import ModeMachine
    from sim.sitl.outputs import Outputs, SimClock
    from sim.sitl.params import ParamTable

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
OK, OFF = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF
STUCK, WRONG = mavlink.FAILURE_TYPE_STUCK, mavlink.FAILURE_TYPE_WRONG
BATTERY, MOTOR = mavlink.FAILURE_UNIT_SYSTEM_BATTERY, mavlink.FAILURE_UNIT_SYSTEM_MOTOR
BARO, MAG = mavlink.FAILURE_UNIT_SENSOR_BARO, mavlink.FAILURE_UNIT_SENSOR_MAG
# esc_status_s::CONNECTED_ESC_MAX: the motor instances FailureInjector addresses (1-based).
CONNECTED_ESC_MAX = 8
_UNIT_NAMES = {BATTERY: "battery", MOTOR: "motor", BARO: "baro", MAG: "mag"}
_TYPE_NAMES = {OK: "ok", OFF: "off", STUCK: "stuck", WRONG: "wrong"}
# COM_LOW_BAT_ACT at the EMERGENCY warning (Failsafe::fromBatteryWarningActParam).
_LOW_BAT_RTL, _LOW_BAT_LAND, _LOW_BAT_RTL_OR_LAND = 1, 2, 3


class FailureUnits:
    """PX4's answers for the battery, motor, baro and mag units, and the battery failsafe."""

    def __init__(
        self,
        params: ParamTable,
        out: Outputs,
        clock: SimClock,
        machine: ModeMachine,
        battery: BatteryModel,
    ) -> None:
        self.params = params
        self.out = out
        self.clock = clock
        self.m = machine
        self.battery = battery
        self.motors_off = 0  # FailureInjector's _esc_blocked bits (reports only)
        self.motors_wrong = 0  # _esc_wrong
        self.sensors: dict[int, int] = {}  # baro / mag: the type in force (not OK)
        self.battery_failsafe = False  # the EMERGENCY failsafe of this arming already acted
        self._delayed: FlavourMode | None = None
        self._delay_until_us = 0

    def handles(self, unit: int) -> bool:
        return unit in _UNIT_NAMES

    def command(self, unit: int, ftype: int, instance: int) -> int:
        """The ACK for ``unit`` (one of :meth:`handles`), ``ftype``, param3 ``instance``."""
        if unit == BATTERY:
            # Only instance 0 is supported; a type other than ok / off is not handled at all
            # (no ACK from PX4: answered UNSUPPORTED here so a client does not time out).
            if ftype not in (OK, OFF) or instance != 0:
                return UNSUPPORTED
            self._battery(ftype == OFF)
            return ACCEPTED
        if unit == MOTOR:
            return self._motor(ftype, instance)
        if ftype not in (OK, OFF, STUCK):
            return UNSUPPORTED
        if ftype == OK:
            self.sensors.pop(unit, None)
        else:
            self.sensors[unit] = ftype
        self._event(unit, ftype, instance)
        return ACCEPTED

    def _event(self, unit: int, ftype: int, instance: int) -> None:
        # "failure", not "type": a truth record's "type" says it is an event.
        self.out.event(
            "failure_injected", unit=_UNIT_NAMES[unit], failure=_TYPE_NAMES[ftype], instance=instance
        )

    def _battery(self, empty: bool) -> None:
        if empty != self.battery.forced_empty:
            self.battery.forced_empty = empty
            self._event(BATTERY, OFF if empty else OK, 0)

    def _motor(self, ftype: int, instance: int) -> int:
        """FailureInjector::update: ok needs instance 0 (all) or 1..CONNECTED_ESC_MAX; off and
        wrong are accepted for any instance (one out of range changes nothing)."""
        if ftype not in (OK, OFF, WRONG):
            return UNSUPPORTED
        if instance == 0:
            bits = (1 << CONNECTED_ESC_MAX) - 1
        else:
            bits = 1 << (instance - 1) if 1 <= instance <= CONNECTED_ESC_MAX else 0
        if ftype == OK:
            if bits == 0:
                return UNSUPPORTED
            self.motors_off &= ~bits
            self.motors_wrong &= ~bits
        elif ftype == OFF:
            self.motors_off |= bits
        else:
            self.motors_wrong |= bits
        self._event(MOTOR, ftype, instance)
        return ACCEPTED

    def tick(self) -> None:
        """The battery EMERGENCY failsafe: once per arming while the pack reads empty."""
        m = self.m
        st = m.s
        if not st.armed:
            self.battery_failsafe = False
            self._delayed = None
            return
        if self._delayed is not None:
            if m.mode is not FlavourMode.AUTO_LOITER:
                self._delayed = None  # the user switched modes during the Hold
            elif self.clock.t_us >= self._delay_until_us:
                mode, self._delayed = self._delayed, None
                m.set_mode(mode, "battery_failsafe")
        if self.battery_failsafe or not self.battery.forced_empty or st.on_ground:
            return
        self.battery_failsafe = True
        act = int(self.params["COM_LOW_BAT_ACT"])
        self.out.event("battery_failsafe", warning="emergency", action=act)
        if act == _LOW_BAT_RTL:
            target = FlavourMode.AUTO_RTL
        elif act in (_LOW_BAT_LAND, _LOW_BAT_RTL_OR_LAND):
            target = FlavourMode.AUTO_LAND
        else:
            return  # Warning: the vehicle flies on
        if m.blind_descent() is not None or m.mode is target:
            # A Descend in force outranks Return / Land (FailsafeBase::getSelectedAction); in
            # the action's mode already, there is nothing to switch to.
            return
        delay_s = self.params["COM_FAIL_ACT_T"]
        if delay_s > 0.1:
            text = f"Failsafe activated: entering Hold for {round(delay_s)} seconds"
            m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, text)  # FailsafeBase::notifyUser
            m.set_mode(FlavourMode.AUTO_LOITER, "battery_failsafe")
            self._delayed = target
            self._delay_until_us = self.clock.t_us + int(round(delay_s * 1e6))
            return
        m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        m.set_mode(target, "battery_failsafe")
