"""ArduPilot's failure injection: SITL parameters (PARAM_SET), not a command, and what
ArduCopter then does.

SIM_BATT_VOLTAGE: the simulated pack's voltage (``libraries/SITL/SITL.cpp``: constant while
SIM_BATT_CAP_AH is 0); the battery monitor's voltage failsafe (``AP_BattMonitor_Backend::
update_failsafes``) fires once the voltage has stayed below BATT_CRT_VOLT / BATT_LOW_VOLT for
BATT_LOW_TIMER s, ``AP_BattMonitor::check_failsafes`` announces it and ``Copter::
handle_battery_failsafe`` flies BATT_FS_CRT_ACT / BATT_FS_LOW_ACT. SIM_RC_FAIL: the simulated
receiver sends no pulses (1) or centred sticks with the throttle at 950 us (2)
(``SITL_State::_read_rc_sitl_input``); ``Copter::read_radio`` fails safe after
FS_RADIO_TIMEOUT_MS without input (1), ``Copter::set_throttle_and_failsafe`` after FS_COUNTER
frames below FS_THR_VALUE (2), unless RC overrides (MANUAL_CONTROL) keep the input alive.
Sources and deviations: sim/sitl/CONTRACT.md "Failure injection: ArduPilot SIM_ parameters".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.modes import Behaviour, FlavourMode

if TYPE_CHECKING:
    from sim.sitl.battery import BatteryModel
    from sim.sitl.mode_machine import ModeMachine
    from sim.sitl.outputs import Outputs, SimClock
    from sim.sitl.params import ParamTable

# ArduCopter config.h FS_RADIO_TIMEOUT_MS: no receiver input for this long fails safe.
FS_RADIO_TIMEOUT_S = 0.5
RC_FAIL_NONE, RC_FAIL_NO_PULSES, RC_FAIL_THROTTLE_950 = 0, 1, 2
THROTTLE_950_US = 950
# FailsafeOption::CONTINUE_IF_LANDING (ArduCopter Copter.h; FS_OPTIONS bit 3).
_FS_OPT_CONTINUE_LANDING = 8
# BatteryFailsafe levels, in AP_BattMonitor's order.
_NONE, _LOW, _CRITICAL = 0, 1, 2


class SimFailures:
    """SIM_BATT_VOLTAGE and SIM_RC_FAIL, read every step, and the failsafes they raise."""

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
        self._batt_v = params["SIM_BATT_VOLTAGE"]
        self._rc_fail = RC_FAIL_NONE
        self._rc_fail_since_us = 0
        self.radio_failsafe = False
        self.batt_level = _NONE  # AP_BattMonitor state.failsafe: only rises
        self._low_since_us: int | None = None
        self._crit_since_us: int | None = None
        self.consumed_mah = 0.0
        self._last_us = clock.t_us

    def tick(self) -> None:
        dt_s = (self.clock.t_us - self._last_us) * 1e-6
        self._last_us = self.clock.t_us
        self.consumed_mah += self.battery.current_ca * 10.0 * dt_s / 3600.0  # cA -> mA, s -> h
        v = self.params["SIM_BATT_VOLTAGE"]
        if v != self._batt_v:
            # From its first change on the pack reads this voltage (before: the scenario's drain).
            self._batt_v = v
            self.battery.voltage_override_v = v
            self.out.event("sim_param_set", param="SIM_BATT_VOLTAGE", value=v)
        self._rc()
        self._battery_failsafe()

    # ------------------------------------------------------------------ SIM_RC_FAIL
    def _rc(self) -> None:
        m = self.m
        fail = int(self.params["SIM_RC_FAIL"])
        if fail != self._rc_fail:
            self._rc_fail = fail
            self._rc_fail_since_us = self.clock.t_us
            self.out.event("sim_param_set", param="SIM_RC_FAIL", value=fail)
            if fail == RC_FAIL_NONE and self.radio_failsafe:
                # Good throttle again: Copter::failsafe_radio_off_event; the mode stays.
                self.radio_failsafe = False
                self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
                self.out.event("rc_regained")
        if fail == RC_FAIL_NONE or self.radio_failsafe or not m.s.armed:
            return
        if m.manual.valid:
            return  # RC overrides keep RC_Channels::read_input alive; the receiver is not read
        if int(self.params["FS_THR_ENABLE"]) == 0:
            return
        if fail == RC_FAIL_NO_PULSES:
            if self.clock.t_us - self._rc_fail_since_us < FS_RADIO_TIMEOUT_S * 1e6:
                return
            timeout_s = FS_RADIO_TIMEOUT_S
        else:
            if THROTTLE_950_US >= self.params["FS_THR_VALUE"]:
                return  # 950 us is not below FS_THR_VALUE: a valid throttle
            timeout_s = 0.0
        self.radio_failsafe = True
        m.manual.apm_radio_failsafe(timeout_s)

    # ------------------------------------------------------------------ battery monitor
    def _battery_failsafe(self) -> None:
        """AP_BattMonitor_Backend::update_failsafes + AP_BattMonitor::check_failsafes (armed)."""
        pr = self.params
        t = self.clock.t_us
        v = self.battery.voltage_v
        timer_us = int(pr["BATT_LOW_TIMER"]) * 1_000_000
        crit = pr["BATT_CRT_VOLT"] > 0 and v < pr["BATT_CRT_VOLT"]
        low = pr["BATT_LOW_VOLT"] > 0 and v < pr["BATT_LOW_VOLT"]
        # Each timer starts when its voltage first drops below and resets when it is above.
        self._crit_since_us = _since(self._crit_since_us, t) if crit else None
        self._low_since_us = _since(self._low_since_us, t) if low else None
        if not self.m.s.armed:
            return
        level = _NONE
        if timer_us > 0 and self._crit_since_us is not None and t - self._crit_since_us > timer_us:
            level = _CRITICAL
        elif timer_us > 0 and self._low_since_us is not None and t - self._low_since_us > timer_us:
            level = _LOW
        if level <= self.batt_level:
            return
        self.batt_level = level
        name = "critical" if level == _CRITICAL else "low"
        act = int(pr["BATT_FS_CRT_ACT"] if level == _CRITICAL else pr["BATT_FS_LOW_ACT"])
        text = f"Battery 1 is {name} {v:.2f}V used {self.consumed_mah:.0f} mAh"
        self.out.statustext(mavlink.MAV_SEVERITY_WARNING, text)
        self.out.event("battery_failsafe", warning=name, action=act, voltage_v=round(v, 3))
        self._copter_battery_failsafe(act)

    def _copter_battery_failsafe(self, act: int) -> None:
        """Copter::handle_battery_failsafe, then do_failsafe_action."""
        m = self.m
        say = m.out.statustext
        if m.s.on_ground:  # should_disarm_on_failsafe (landed)
            m.disarm("battery_failsafe")
            say(mavlink.MAV_SEVERITY_WARNING, "Battery Failsafe - Disarming")
            return
        landing = m.behaviour is Behaviour.LAND or (m.behaviour is Behaviour.RTL and m.rtl_phase == "land")
        if landing and int(self.params["FS_OPTIONS"]) & _FS_OPT_CONTINUE_LANDING and act != 0:
            say(mavlink.MAV_SEVERITY_WARNING, "Battery Failsafe - Continuing Landing")
            act = 1
        else:
            say(mavlink.MAV_SEVERITY_WARNING, "Battery Failsafe")
        if act == 0:
            return
        if act == 5:  # Terminate: motors off (flight termination is not modelled apart)
            m.disarm("battery_failsafe")
            return
        if act == 1:
            target = FlavourMode.LAND
        elif act == 7:
            target = FlavourMode.BRAKE  # BRAKE_LAND: brake (then land, not modelled)
        else:  # 2 RTL; 3, 4 SmartRTL (flown as RTL here); 6 DO_LAND_START or RTL
            target = FlavourMode.RTL
        if m.mode is not target:
            m.set_mode(target, "battery_failsafe")


def _since(start_us: int | None, now_us: int) -> int:
    return now_us if start_us is None else start_us
