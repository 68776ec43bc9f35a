"""The battery: linear drain while armed, low / critical warnings, voltage for telemetry.

Failure injection may force the reported pack empty (PX4's battery simulator) or hold the
voltage at a value (ArduPilot's SIM_BATT_VOLTAGE); the drain model runs on underneath.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.kinematics import KinematicState
from sim.sitl.outputs import Outputs
from sim.sitl.scenario import BatteryParams


class BatteryModel:
    def __init__(self, params: BatteryParams, state: KinematicState, out: Outputs) -> None:
        self.p = params
        self.s = state
        self.out = out
        self.pct = params.start_pct
        self.low_sent = False
        self.critical_sent = False
        self.forced_empty = False  # PX4 FAILURE_UNIT_SYSTEM_BATTERY off
        self.voltage_override_v: float | None = None  # ArduPilot SIM_BATT_VOLTAGE

    @property
    def voltage_v(self) -> float:
        b = self.p
        if self.forced_empty:
            return b.voltage_empty_v
        if self.voltage_override_v is not None:
            return self.voltage_override_v
        return b.voltage_empty_v + (b.voltage_full_v - b.voltage_empty_v) * self.pct / 100.0

    @property
    def reported_pct(self) -> float:
        """Remaining charge as telemetry reports it (0 while forced empty)."""
        return 0.0 if self.forced_empty else self.pct

    @property
    def current_ca(self) -> int:
        """Current drawn, cA (idle when disarmed)."""
        return 1500 if self.s.armed else 50

    def step(self, dt: float) -> bool:
        """Drain ``dt`` s; True when the level has just become critical while armed (the
        caller lands the vehicle)."""
        b = self.p
        if self.s.armed:
            self.pct = max(0.0, self.pct - b.drain_pct_per_s * dt)
        if not self.low_sent and self.pct <= b.low_pct:
            self.low_sent = True
            self.out.event("battery_low", pct=round(self.pct, 2))
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Low battery")
        if not self.critical_sent and self.pct <= b.critical_pct and self.s.armed:
            self.critical_sent = True
            self.out.event("battery_critical", pct=round(self.pct, 2))
            self.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Battery critical: landing")
            return True
        return False
