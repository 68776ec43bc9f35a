"""Telemetry: the message builders and the stream schedule (sim time).

Each stream has a period (None = off, SET_MESSAGE_INTERVAL changes it) and a next due
time; ``tick()`` sends what is due. The builders also answer REQUEST_MESSAGE.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.plume import reference_threshold
from sim.sitl import imu
from sim.sitl import modes as M
from sim.sitl.battery import BatteryModel
from sim.sitl.default_rates import default_rates_hz, streams_from_boot
from sim.sitl.estimators import OdourSensor, WindEstimator
from sim.sitl.gps_origin import GpsOrigin
from sim.sitl.kinematics import GRAVITY_M_S2, KinematicState
from sim.sitl.mode_machine import ModeMachine
from sim.sitl.outputs import Outputs, SimClock
from sim.sitl.params import ParamTable
from sim.sitl.scenario import Scenario
from sim.sitl.sensor import OdourResponse
from sim.sitl.streams import Stream, stream

EARTH_RADIUS_M = 6378137.0

S = mavlink
# ArduPilot Copter (GCS_Copter / GCS_Common.cpp update_sensor_status_flags): the default
# sensors (MAVLINK_SENSOR_PRESENT_DEFAULT) plus compass, GPS, battery; PREARM_CHECK present.
_APM_PRESENT = (
    S.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | S.MAV_SYS_STATUS_AHRS
    | S.MAV_SYS_STATUS_SENSOR_3D_MAG
    | S.MAV_SYS_STATUS_SENSOR_GPS
    | S.MAV_SYS_STATUS_SENSOR_BATTERY
    | S.MAV_SYS_STATUS_PREARM_CHECK
)
_APM_ESTIMATOR = S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS
# PX4 (mavlink/streams/SYS_STATUS.hpp): only the health-report components; present if
# present, healthy unless reporting an error, enabled if present or unhealthy.
_PX4_PRESENT = (
    S.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | S.MAV_SYS_STATUS_SENSOR_3D_MAG
    | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | S.MAV_SYS_STATUS_SENSOR_GPS
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_AHRS
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | S.MAV_SYS_STATUS_SENSOR_BATTERY
)
_PX4_REPORTED = (
    _PX4_PRESENT
    | S.MAV_SYS_STATUS_RECOVERY_SYSTEM
    | S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | S.MAV_SYS_STATUS_LOGGING
    | S.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
)
# No RC: rcAndDataLinkCheck reports "No manual control input" (remote_control unhealthy).
_PX4_ALWAYS_UNHEALTHY = S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
# The estimator components (gps, attitude and local position estimates) until converged.
_PX4_ESTIMATOR = (
    S.MAV_SYS_STATUS_SENSOR_GPS
    | S.MAV_SYS_STATUS_AHRS
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
)


class TelemetryStreams:
    def __init__(
        self,
        flavour: str,
        scenario: Scenario,
        seed: int,
        state: KinematicState,
        machine: ModeMachine,
        battery: BatteryModel,
        wind: WindEstimator,
        odour: OdourSensor,
        params: ParamTable,
        clock: SimClock,
        out: Outputs,
        lockstep_timesync: bool,
    ) -> None:
        self.flavour = flavour
        self.px4 = flavour == M.PX4
        self.scenario = scenario
        # The estimator's origin: the local frame, SET_GPS_GLOBAL_ORIGIN, GPS_GLOBAL_ORIGIN.
        self.origin = GpsOrigin(flavour, scenario, clock, out, lambda: machine.position_valid(), state)
        self.seed = seed
        self.s = state
        self.machine = machine
        self.battery = battery
        self.wind = wind
        self.odour = odour
        self.params = params
        self.clock = clock
        self.out = out
        self.mav = out.mav
        self.odour_response = self._odour_response(scenario, seed)
        # The lagged sensor's held concentration is refreshed once per plume step.
        self._sensor_period_us = int(round(scenario.world.dt_s * 1e6))
        self._sensor_next_us = 0

        self._schedule(scenario, lockstep_timesync)
        self._builders()

    def _schedule(self, scenario: Scenario, lockstep_timesync: bool) -> None:
        """Each stream's rate from boot (TIMESYNC at 10 Hz for lockstep) and its next due time."""
        sens = scenario.sensors
        rates = default_rates_hz(scenario.telemetry_rates, self.px4, sens.wind_rate_hz, sens.odour_rate_hz)
        self._later_streams_on = streams_from_boot(scenario.telemetry_rates, self.px4)
        if lockstep_timesync:
            rates["TIMESYNC"] = 10.0
        self.default_period_us = {k: int(round(1e6 / v)) for k, v in rates.items()}
        # name -> [period_us or None, next_due_us]
        self.streams: dict[str, list] = {k: [p, 0] for k, p in self.default_period_us.items()}
        self.next_due_us = 0

    def _builders(self) -> None:
        """The message builders by stream name, and the stream of each message id."""
        self.builders: dict[str, Callable[[], object]] = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "ATTITUDE": self.attitude,
            "LOCAL_POSITION_NED": self.local_position,
            "GLOBAL_POSITION_INT": self.global_position,
            "GPS_RAW_INT": self.gps_raw,
            "HOME_POSITION": self.home_position,
            "BATTERY_STATUS": self.battery_status,
            "WIND_COV": self.wind_cov,
            "WIND": self.wind_msg,
            "ODOR": self.odour_msg,
            "TIMESYNC": self.timesync_request,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "GPS_GLOBAL_ORIGIN": self.origin.message,  # on request (or an interval)
        }
        # What a stream sends where it differs from the answer to a request.
        self.stream_builders: dict[str, Callable[[], object]] = {}
        if self.px4:  # PX4's GPS_GLOBAL_ORIGIN stream sends on a change only
            self.stream_builders["GPS_GLOBAL_ORIGIN"] = self.origin.on_change
        if self.px4:  # on request only, as PX4's onboard link (ArduPilot's is not modelled)
            self.builders["HIGHRES_IMU"] = self.highres_imu
        # Message id -> stream / on-request builder name.
        self.names_by_id: dict[int, str] = {}
        for name in self.builders:
            mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if name == "ODOR":
                mid = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
            if mid is not None:
                self.names_by_id[mid] = name

    def _odour_response(self, scenario: Scenario, seed: int) -> OdourResponse:
        sens = scenario.sensors
        # Its own stream (sim.sitl.streams), drawn
        # from only when the sensor is noisy: a noiseless sensor changes no other number.
        rng = None
        noise = sens.odour_noise_abs(reference_threshold(scenario.world.plume))
        if noise > 0:
            rng = stream(seed, Stream.ODOUR_NOISE)
        rise_s, decay_s = sens.odour_time_constants()
        return OdourResponse(self.odour.now, rise_s=rise_s, decay_s=decay_s, noise=noise, rng=rng)

    # ------------------------------------------------------------------ schedule
    def tick(self) -> None:
        """Send every stream that is due now (and refresh the lagged odour sensor)."""
        t = self.clock.t_us
        nxt = None
        if self.odour_response.lagged:
            if t >= self._sensor_next_us:
                self.odour_response.update(self.clock.t_s)
                # On the plume's step grid (the first tick may come one autopilot step late).
                self._sensor_next_us = (t // self._sensor_period_us + 1) * self._sensor_period_us
            nxt = self._sensor_next_us
        for name, st in self.streams.items():
            period = st[0]
            if period is None:
                continue
            if t >= st[1]:
                m = self.stream_builders.get(name, self.builders[name])()
                if m is not None:
                    self.out.send(m)
                st[1] += period
                if st[1] <= t:
                    st[1] = t + period
            if nxt is None or st[1] < nxt:
                nxt = st[1]
        self.next_due_us = nxt if nxt is not None else t + 1_000_000

    def add_stream(self, name: str, mid: int, builder: Callable[[], object], rate_hz: float) -> None:
        """A stream another part builds (the mission protocol's MISSION_CURRENT)."""
        self.builders[name] = builder
        self.names_by_id[mid] = name
        if self._later_streams_on:
            self.default_period_us[name] = int(round(1e6 / rate_hz))
        self.streams[name] = [self.default_period_us.get(name), 0]
        self.next_due_us = min(self.next_due_us, self.clock.t_us)

    def set_interval(self, name: str, period_us: int | None) -> None:
        """Change a stream's period (None = off); it is next sent now."""
        self.streams[name] = [period_us, self.clock.t_us]
        self.next_due_us = self.clock.t_us

    # ------------------------------------------------------------------ builders
    def latlon(self, north_m: float, east_m: float) -> tuple[float, float]:
        h = self.scenario.home
        lat = h.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = h.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))))
        return lat, lon

    def _booting(self) -> bool:
        return self.clock.t_s < self.scenario.vehicle.prearm_delay_s

    def heartbeat(self):
        mode = self.machine.mode
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode.guided_flag:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if mode.auto_flag:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.s.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.s.armed else mavlink.MAV_STATE_STANDBY
        if self._booting():
            status = mavlink.MAV_STATE_BOOT
        ap = mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, ap, base, mode.custom_mode, status, 3)

    def sensor_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, health) as the flavour sets them."""
        booting = self._booting()
        if self.px4:
            unhealthy = _PX4_ALWAYS_UNHEALTHY | (_PX4_ESTIMATOR if booting else 0)
            health = _PX4_REPORTED & ~unhealthy
            enabled = _PX4_PRESENT | (_PX4_REPORTED & ~health)
            if self.machine.can_arm:  # PX4 sends the pre-arm state only as a health bit
                health |= S.MAV_SYS_STATUS_PREARM_CHECK
            return _PX4_PRESENT, enabled, health
        health = _APM_PRESENT
        if booting:
            health &= ~_APM_ESTIMATOR
        if not (self.s.armed or self.machine.ready_to_arm):  # "healthy if armed or checks pass"
            health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
        # No fence: not present, not enabled, and healthy (AC_Fence::sys_status_failed is
        # false when no fence is present); MAVProxy says "fence breach" when this bit clears.
        return _APM_PRESENT, _APM_PRESENT, health | S.MAV_SYS_STATUS_GEOFENCE

    def sys_status(self):
        present, enabled, health = self.sensor_bits()
        mv = int(self.battery.voltage_v * 1000)
        return self.mav.sys_status_encode(
            present,
            enabled,
            health,
            200,
            mv,
            self.battery.current_ca,
            int(round(self.battery.reported_pct)),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def battery_status(self):
        mv = int(self.battery.voltage_v * 1000)
        cells = [mv] + [65535] * 9
        return self.mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            2500,
            cells,
            self.battery.current_ca,
            -1,
            -1,
            int(round(self.battery.reported_pct)),
        )

    def extended_sys_state(self):
        # A quadrotor is not a VTOL: vtol_state UNDEFINED (as PX4 sends for multicopters).
        return self.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self.machine.landed_state()
        )

    def attitude(self):
        # Tilt from the horizontal acceleration in body axes (small-angle multicopter).
        st = self.s
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        af = st.acc[0] * c + st.acc[1] * s
        ar = -st.acc[0] * s + st.acc[1] * c
        pitch = -math.atan2(af, GRAVITY_M_S2)
        roll = math.atan2(ar, GRAVITY_M_S2)
        return self.mav.attitude_encode(
            self.clock.time_boot_ms, roll, pitch, st.yaw_rad, 0.0, 0.0, st.yaw_rate_rad_s
        )

    def to_local(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """A scenario-NED point in the autopilot's local NED (``gps_origin.GpsOrigin``)."""
        return self.origin.to_local(north_m, east_m, down_m)

    def local_position(self):
        p, v = self.to_local(*self.s.pos), self.s.vel
        return self.mav.local_position_ned_encode(self.clock.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def global_position(self):
        p, v = self.s.pos, self.s.vel
        lat, lon = self.latlon(p[0], p[1])
        alt_mm = int(round((self.scenario.home.alt_m - p[2]) * 1000))
        hdg = int(round(math.degrees(self.s.yaw_rad) % 360.0 * 100)) % 36000
        return self.mav.global_position_int_encode(
            self.clock.time_boot_ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            alt_mm,
            int(round(-p[2] * 1000)),
            _i16(v[0] * 100),
            _i16(v[1] * 100),
            _i16(v[2] * 100),
            hdg,
        )

    def gps_raw(self):
        p, v = self.s.pos, self.s.vel
        lat, lon = self.latlon(p[0], p[1])
        fix = 0 if self._booting() else 3
        vel = int(round(math.hypot(v[0], v[1]) * 100))
        cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360 * 100)) % 36000
        return self.mav.gps_raw_int_encode(
            self.clock.t_us,
            fix,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((self.scenario.home.alt_m - p[2]) * 1000)),
            80,
            120,
            min(vel, 65534),
            cog,
            14,
        )

    def home_position(self):
        h = self.scenario.home
        self.origin.check_home()  # PX4 may set home again here (disarmed, after an origin move)
        hn, he, hd = self.s.home_ned
        lat, lon = self.latlon(hn, he)
        x, y, z = self.origin.home_local((hn, he, hd))  # as each flavour keeps it (gps_origin)
        return self.mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((h.alt_m - hd) * 1000)),
            x,
            y,
            z,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.clock.t_us,
        )

    def _wind_silent(self) -> bool:
        f = self.scenario.faults
        return f.wind_silent_after_s is not None and self.clock.t_s >= f.wind_silent_after_s

    def wind_cov(self):
        # PX4 sends WIND_COV only once EKF2 published a wind estimate (WIND_COV.hpp get_size /
        # send on vehicle_wind update; EKF2::PublishWindEstimate only if get_wind_status()).
        if self._wind_silent() or not self.wind.available:
            return None
        n, e = self.wind.sample_ne()
        alt = self.scenario.home.alt_m - self.s.pos[2]
        drag = self.wind.drag
        if drag is not None:
            # var_horiz = variance_north + variance_east; horiz_accuracy 0 (WIND_COV.hpp).
            var = min(2.0 * drag.variance_m2_s2, 1e6)
            return self.mav.wind_cov_encode(self.clock.t_us, n, e, 0.0, var, 0.0, alt, 0.0, 0.0)
        s = self.scenario.sensors.wind_noise_m_s
        return self.mav.wind_cov_encode(self.clock.t_us, n, e, 0.0, s, 0.0, alt, s, 0.0)

    def wind_msg(self):
        # ArduPilot Copter sends WIND only with an airspeed estimate (GCS_MAVLINK_Copter::
        # send_wind): NavEKF3_core::getAirSpdVec is true once the EKF aids, wind states or not;
        # the wind sent is the states (zero before they first ran: speed 0, direction 180).
        if self._wind_silent() or not self.wind.available:
            return None
        n, e = self.wind.sample_ne()
        # ArduPilot: direction the wind comes FROM, degrees.
        direction = math.degrees(math.atan2(-e, -n)) % 360.0
        return self.mav.wind_encode(direction, math.hypot(n, e), 0.0)

    def odour_msg(self):
        f = self.scenario.faults
        if f.odour_silent_after_s is not None and self.clock.t_s >= f.odour_silent_after_s:
            return None
        return self.mav.named_value_float_encode(
            self.clock.time_boot_ms, b"ODOR", self.odour_response.read(self.clock.t_s)
        )

    def highres_imu(self):
        st = self.s
        alt_m = self.scenario.home.alt_m - st.pos[2]
        return imu.highres_imu(self.mav, self.clock.t_us, st.acc, st.yaw_rad, st.yaw_rate_rad_s, alt_m)

    def timesync_request(self):
        return self.mav.timesync_encode(0, self.clock.t_us * 1000)

    def autopilot_version(self):
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
        )
        sw = M.FLIGHT_SW_VERSION[M.PX4 if self.px4 else M.ARDUPILOT]
        if self.px4:
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        else:
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return self.mav.autopilot_version_encode(
            caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x504C554D45 + self.seed
        )

    def param_value(self, name: str):
        return self.mav.param_value_encode(
            name.encode(),
            self.params.wire_value(name),
            self.params.mav_type(name),
            len(self.params),
            self.params.index(name),
        )


def _i16(v: float) -> int:
    return max(-32767, min(32767, int(round(v))))
