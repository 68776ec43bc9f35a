"""MAV_CMD_INJECT_FAILURE (PX4, SYS_FAILURE_EN): the GPS switched off and on, and what
losing it does to the vehicle's position estimate, telemetry and mode.

PX4 (``MavlinkReceiver::handle_message_command_both``): refused (DENIED) unless
SYS_FAILURE_EN is 1; otherwise the command goes to the module that handles its unit, which
answers (``SimulatorMavlink::check_failure_injections`` for the simulated sensors,
``FailureInjector::update`` for motors). GPS off: no GPS data; the estimator dead-reckons
for EKF2_NOAID_TOUT, then its position is invalid: no LOCAL_POSITION_NED /
GLOBAL_POSITION_INT, and a vehicle flying a mode that needs a position descends blind (PX4's
Descend, reported as AUTO.LAND) or, in POSCTL, falls back to ALTCTL. ArduPilot has no
handler: UNSUPPORTED. Sources and deviations: sim/sitl/CONTRACT.md "Failure injection".
The other PX4 units: sim.sitl.failure_units; ArduPilot's SIM_ parameters (its way of
injecting failures): sim.sitl.sim_failures.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.attitude_target import LEVEL, AttitudeTarget
from sim.sitl.failure_units import FailureUnits
from sim.sitl.modes import PX4_NO_POSITION_MODES, FlavourMode
from sim.sitl.sim_failures import SimFailures

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
GPS = mavlink.FAILURE_UNIT_SENSOR_GPS
TYPE_OK, TYPE_OFF = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF
POSITION_STREAMS = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")


class FailureInjection:
    def __init__(self, flavour: str, params, out, clock, machine, telemetry, battery) -> None:
        self.px4 = flavour == "px4"
        # PX4: the other units' handlers; ArduPilot: its SIM_ parameters.
        self.units = FailureUnits(params, out, clock, machine, battery) if self.px4 else None
        self.sim = None if self.px4 else SimFailures(params, out, clock, machine, battery)
        self.params = params
        self.out = out
        self.clock = clock
        self.m = machine
        self.gps_off_since_us: int | None = None
        self.blind = False  # descending without a position (PX4 Descend)
        for name in (*POSITION_STREAMS, "GPS_RAW_INT"):
            if name in telemetry.builders:
                telemetry.builders[name] = self._gated(name, telemetry.builders[name])
        machine.position_valid = lambda: self.position_valid
        machine.blind_descent = self.descent_command

    @property
    def position_valid(self) -> bool:
        """The estimator's position: valid until EKF2_NOAID_TOUT after the GPS went off."""
        t0 = self.gps_off_since_us
        return t0 is None or self.clock.t_us < t0 + self.params["EKF2_NOAID_TOUT"]

    def _gated(self, name: str, builder):
        def build():
            if name == "GPS_RAW_INT" and self.gps_off_since_us is not None:
                return None  # no GPS data: the stream has nothing new to send
            if name in POSITION_STREAMS and not self.position_valid:
                return None
            return builder()

        return build

    def command(self, p: tuple) -> int:
        if not self.px4:
            return UNSUPPORTED  # GCS_MAVLINK::handle_command_int_packet has no INJECT_FAILURE
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return DENIED
        if not all(v == v and abs(v) < 1e6 for v in p[:3]):
            return UNSUPPORTED
        unit, ftype, instance = (int(v + 0.5) for v in p[:3])
        if unit == GPS and ftype in (TYPE_OFF, TYPE_OK):
            self._gps(ftype == TYPE_OFF)
            return ACCEPTED
        if self.units is not None and self.units.handles(unit):
            return self.units.command(unit, ftype, instance)
        # GPS stuck/wrong/...: the simulator handles the unit but not the type. Gyro, accel,
        # airspeed and VIO, which PX4 SITL accepts, are not modelled here; the RC and MAVLink
        # signals and the other units no PX4 module acts on (answered so clients do not wait).
        return UNSUPPORTED

    def _gps(self, off: bool) -> None:
        if off and self.gps_off_since_us is None:
            self.gps_off_since_us = self.clock.t_us
            self.out.event("failure_injected", unit="gps", failure="off")
        elif not off and self.gps_off_since_us is not None:
            self.gps_off_since_us = None
            self.blind = False
            self.out.event("failure_injected", unit="gps", failure="ok")

    def tick(self) -> None:
        """The units' rules, then position lost in the air: the failsafe once, when the
        estimate goes invalid."""
        if self.units is not None:
            self.units.tick()
        if self.sim is not None:
            self.sim.tick()
        m = self.m
        st = m.s
        if self.position_valid or self.blind or not st.armed or st.on_ground:
            return
        mode = m.mode
        if mode in PX4_NO_POSITION_MODES:
            return
        self.blind = True
        self.out.event("position_loss_failsafe", mode=mode.label)
        if mode is FlavourMode.POSCTL:
            # Failsafe::checkModeFallback: PosCtrl -> AltCtrl.
            target = FlavourMode.ALTCTL
        else:
            target = FlavourMode.AUTO_LAND  # Descend: PX4 reports it as AUTO.LAND
        m.out.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated")  # FailsafeBase::notifyUser
        m.set_mode(target, "position_loss")

    def descent_command(self) -> AttitudeTarget | None:
        """Descend: level, MPC_LAND_SPEED down, no horizontal control (drifts with the air)."""
        m = self.m
        if not self.blind or m.mode is not FlavourMode.AUTO_LAND:
            return None
        return AttitudeTarget(LEVEL, m.s.yaw_rad, None, -m.params.land_speed_m_s, self.clock.t_us)
