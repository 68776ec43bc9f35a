"""The SITL autopilot core: a sans-I/O MAVLink vehicle stepped in simulation time.

``Autopilot.handle(msg)`` takes one decoded MAVLink message, ``Autopilot.step(dt_s)``
advances the vehicle, the world, the timers and the telemetry schedule by ``dt_s`` of sim
time, and ``take_outbox()`` returns the messages to send. No sockets, no wall clock, no
global randomness: the I/O runner (``sim.sitl.runner``) wraps it, tests step it directly.

Every timing rule (offboard stream rate and loss, GUIDED timeout, pre-arm, auto-disarm,
telemetry rates, faults) is evaluated against the sim clock ``t_us``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl import modes as M
from sim.sitl.params import ParamTable, build_params
from sim.sitl.scenario import Scenario
from sim.sitl.truth import Truth
from sim.sitl.world import World

SYSID = 1
COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
EARTH_RADIUS_M = 6378137.0
GRAVITY_M_S2 = 9.80665

# MAV_RESULT
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

# SET_POSITION_TARGET type_mask bits.
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED = mavlink.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED
FRAME_BODY_FRD = 12
SETPOINT_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED,
                   FRAME_BODY_FRD)

# PX4: OFFBOARD needs setpoints "streaming > 2 Hz": the last 3 arrived within 1 s (sim) and
# the newest is at most 0.5 s old.
STREAM_WINDOW_US = 1_000_000
STREAM_FRESH_US = 500_000
STREAM_COUNT = 3

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
            | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
# Unhealthy until the estimator has converged (pre-arm delay).
_ESTIMATOR = mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK

# Default telemetry rates, Hz (sim time). Wind and odour come from the scenario.
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 20.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 2.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 1.0,
}


@dataclass
class Setpoint:
    """An offboard / guided target in local NED; None = axis not commanded."""

    pos: tuple[float | None, float | None, float | None]
    vel: tuple[float | None, float | None, float | None]
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    t_us: int

    @property
    def has_velocity(self) -> bool:
        return any(v is not None for v in self.vel) and all(p is None for p in self.pos)


class Autopilot:
    """A PX4- or ArduPilot-flavoured multicopter autopilot, stepped in sim time.

    Parameters
    ----------
    scenario: the world and the vehicle.
    flavour: ``"px4"`` or ``"ardupilot"``.
    seed: seeds the wind/plume (``SeedSequence(seed)`` child 0) and the sensors (child 1).
    truth_sink: called with every truth record (state samples, events, final).
    lockstep_timesync: also send TIMESYNC requests at 10 Hz so that clients which answer
        them echo the vehicle time (used by ``--lockstep``).
    """

    def __init__(self, scenario: Scenario, flavour: str = M.PX4, seed: int = 0,
                 truth_sink: Callable[[dict], None] | None = None,
                 lockstep_timesync: bool = False) -> None:
        if flavour not in M.FLAVOURS:
            raise ValueError(f"flavour must be one of {M.FLAVOURS}, got {flavour!r}")
        self.scenario = scenario
        self.flavour = flavour
        self.px4 = flavour == M.PX4
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        world_ss, sensor_ss = ss.spawn(2)
        self._sensor_rng = np.random.default_rng(sensor_ss)
        self.world = World(scenario, np.random.default_rng(world_ss), self._sensor_rng)
        self.mav = mavlink.MAVLink(None, SYSID, COMPID)  # message construction only
        self.params: ParamTable = build_params(flavour, scenario)
        self.truth = Truth(scenario.radii_m, scenario.world.plume.source_height_m, truth_sink)
        self.outbox: list = []
        self.counters: dict[str, int] = {}
        self.statustexts: list[str] = []

        # Clock.
        self.t_us = 0
        self.step_us = int(round(scenario.step_s * 1e6))

        # Vehicle state (local NED, m, m/s, rad).
        sn, se, sd = (float(v) for v in scenario.vehicle_start_ned_m)
        self.pos = [sn, se, sd]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.yaw_rad = (math.radians(scenario.vehicle_start_yaw_deg) + math.pi) % (2 * math.pi) - math.pi
        self.yaw_rate_rad_s = 0.0
        # Home is where the vehicle is when the estimator comes up (it starts on the ground) and
        # is reset where it arms, as on PX4/ArduPilot; never the local origin (the source).
        self.home_ned = (sn, se, 0.0)
        self.armed = False
        self.on_ground = sd >= -1e-6
        self.flown_since_arm = False
        self.ground_since_us = 0
        # PX4 without RC boots in Hold; ArduPilot Copter in STABILIZE.
        self.mode = "AUTO.LOITER" if self.px4 else "STABILIZE"
        self.hold_ned = list(self.pos)
        # Entering a hold: brake to a stop first, then hold where it stopped (PX4 Hold,
        # ArduPilot BRAKE/LOITER, GUIDED after a timeout) rather than fly back.
        self.braking = False
        self.land_ne = (sn, se)
        self.rtl_phase = "climb"
        self.takeoff_target_d: float | None = None
        self.takeoff_ne = (sn, se)
        self.guided_takeoff = False
        self.setpoint: Setpoint | None = None
        self.sp_times_us: deque[int] = deque(maxlen=STREAM_COUNT)
        self.last_sp_us: int | None = None
        self.guided_timed_out = False
        self.battery_pct = scenario.battery.start_pct
        self.battery_low_sent = False
        self.battery_critical_sent = False
        self.takeover_done = False
        self.link_was_up = True
        self.last_echo_ms: int | None = None  # newest vehicle time_boot_ms the client echoed
        self.timesync_requests = lockstep_timesync

        # Wind estimator state.
        self._turb_ne = (0.0, 0.0)
        self._turb_next_us = 0
        w = self.world.mean_wind_ned(0.0)
        self.wind_lp_ne = [w[0], w[1]]

        # Telemetry schedule: name -> [period_us or None, next_due_us].
        sens = scenario.sensors
        rates = dict(DEFAULT_RATES_HZ)
        rates["WIND_COV" if self.px4 else "WIND"] = sens.wind_rate_hz
        rates["ODOR"] = sens.odor_rate_hz
        if lockstep_timesync:
            rates["TIMESYNC"] = 10.0
        self.default_period_us = {k: int(round(1e6 / v)) for k, v in rates.items()}
        self.streams: dict[str, list] = {k: [p, 0] for k, p in self.default_period_us.items()}
        self._next_due_us = 0
        self._truth_period_us = int(round(1e6 / scenario.truth_rate_hz))
        self._truth_next_us = 0

        self._handlers = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_read,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_list,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_PING: self._on_ping,
        }
        self._builders = {
            "HEARTBEAT": self._msg_heartbeat,
            "SYS_STATUS": self._msg_sys_status,
            "EXTENDED_SYS_STATE": self._msg_extended_sys_state,
            "ATTITUDE": self._msg_attitude,
            "LOCAL_POSITION_NED": self._msg_local_position,
            "GLOBAL_POSITION_INT": self._msg_global_position,
            "GPS_RAW_INT": self._msg_gps_raw,
            "HOME_POSITION": self._msg_home_position,
            "BATTERY_STATUS": self._msg_battery,
            "WIND_COV": self._msg_wind_cov,
            "WIND": self._msg_wind,
            "ODOR": self._msg_odor,
            "TIMESYNC": self._msg_timesync_request,
            "AUTOPILOT_VERSION": self._msg_autopilot_version,
        }
        # Message id -> stream / on-request builder name.
        self._msg_names = {}
        for name in self._builders:
            mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if name == "ODOR":
                mid = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
            if mid is not None:
                self._msg_names[mid] = name
        self.truth.event(0.0, "boot", flavour=flavour, seed=self.seed, mode=self.mode)

    # ------------------------------------------------------------------ public API
    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def time_boot_ms(self) -> int:
        return self.t_us // 1000

    @property
    def link_up(self) -> bool:
        d = self.scenario.faults.link_drop
        if d is None:
            return True
        return not (d.start_s <= self.t_s < d.start_s + d.duration_s)

    @property
    def in_air(self) -> bool:
        return not self.on_ground

    @property
    def ready_to_arm(self) -> bool:
        return (self.t_s >= self.scenario.vehicle.prearm_delay_s and not self.scenario.faults.deny_arming
                and self.battery_pct > self.scenario.battery.critical_pct)

    def take_outbox(self) -> list:
        out, self.outbox = self.outbox, []
        return out

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def plume_xy(self) -> tuple[float, float]:
        return self.world.frame.to_plume(self.pos[0], self.pos[1])

    def odor_height_m(self) -> float:
        return -self.pos[2] + self.scenario.sensors.odor_height_offset_m

    def odor_now(self) -> float:
        """Concentration the odour sensor sees now (plume state at ``world.t_s``)."""
        return self.world.concentration_ned(self.pos[0], self.pos[1], self.odor_height_m())

    def state_record(self) -> dict:
        x, y = self.plume_xy()
        return {"type": "state", "t_s": round(self.t_s, 6),
                "ned_m": [round(v, 4) for v in self.pos],
                "plume_xy_m": [round(x, 4), round(y, 4)],
                "vel_ned_m_s": [round(v, 4) for v in self.vel],
                "yaw_deg": round(math.degrees(self.yaw_rad), 2),
                "mode": self.mode, "armed": self.armed, "in_air": self.in_air,
                "odor": self.odor_now(), "battery_pct": round(self.battery_pct, 3)}

    def final_record(self, extra: dict | None = None) -> dict:
        info = {"flavour": self.flavour, "seed": self.seed, "final_ned_m": list(self.pos),
                "mode": self.mode, "armed": self.armed, "landed": self.on_ground,
                "counters": dict(self.counters)}
        if extra:
            info.update(extra)
        return self.truth.final(self.t_s, info)

    def handle(self, msg) -> None:
        """Process one decoded MAVLink message (invalid or foreign input changes nothing)."""
        if not self.link_up:
            self.count("rx_dropped_link")
            return
        if msg is None or msg.get_type() == "BAD_DATA":
            self.count("rx_bad")
            return
        h = self._handlers.get(msg.get_msgId())
        if h is None:
            self.count("rx_ignored")
            return
        try:
            h(msg)
        except (ValueError, TypeError, OverflowError, AttributeError, KeyError, IndexError) as e:
            # Never crash on input; counted so tests can prove no handler is broken.
            self.count("handler_errors")
            self.statustexts.append(f"handler error {type(e).__name__}: {e}")

    def step(self, dt_s: float | None = None) -> None:
        """Advance by ``dt_s`` sim seconds (default: the scenario's step_s)."""
        dt_us = self.step_us if dt_s is None else int(round(dt_s * 1e6))
        if dt_us <= 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.t_us += dt_us
        dt = dt_us * 1e-6
        self._faults()
        self._timing_rules()
        self._physics(dt)
        self._battery(dt)
        self.world.advance_to(self.t_s)
        self._wind_estimator(dt)
        x, y = self.plume_xy()
        self.truth.update(self.t_s, dt, self.pos[0], self.pos[1], -self.pos[2], x, y, self.in_air)
        if self.t_us >= self._truth_next_us:
            self._truth_next_us = self.t_us + self._truth_period_us
            if self.truth.sink is not None:
                self.truth.emit(self.state_record())
        if self.t_us >= self._next_due_us:
            self._telemetry()

    # ------------------------------------------------------------------ output helpers
    def _send(self, msg) -> None:
        if self.link_up:
            self.outbox.append(msg)
        else:
            self.count("tx_dropped_link")

    def _statustext(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        self._send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _ack(self, msg, command: int, result: int) -> None:
        self.count(f"ack_{result}")
        self._send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent()))

    def _event(self, name: str, **extra: object) -> None:
        self.truth.event(self.t_s, name, **extra)

    # ------------------------------------------------------------------ modes
    def _set_mode(self, mode: str, cause: str) -> None:
        if mode == self.mode:
            return
        old = self.mode
        self.mode = mode
        beh = M.behaviour(self.flavour, mode)
        self.hold_ned = list(self.pos)
        self.braking = self.in_air
        if beh == "land":
            self.land_ne = (self.pos[0], self.pos[1])
        elif beh == "rtl":
            self.rtl_phase = "climb"
        if mode != "GUIDED":
            self.guided_takeoff = False
        if beh != "takeoff" and not self.guided_takeoff:
            self.takeoff_target_d = None
        if beh == "guided":
            # Entering GUIDED: hold here until a target arrives.
            self.setpoint = None
            self.guided_timed_out = False
        self._event("mode_change", **{"from": old, "to": mode, "cause": cause})
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"Mode {mode}")

    def _request_mode(self, mode: str | None) -> int:
        """A mode change asked for by the client; returns the MAV_RESULT."""
        if mode is None:
            return DENIED
        beh = M.behaviour(self.flavour, mode)
        if beh in ("offboard", "guided") and self.scenario.faults.refuse_offboard:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{mode} refused")
            return DENIED
        if beh == "offboard" and not self._stream_ok():
            self._statustext(mavlink.MAV_SEVERITY_WARNING, "Offboard refused: no setpoint stream")
            return TEMP_REJECTED
        if mode in ("AUTO.MISSION", "AUTO"):
            return DENIED  # no mission support
        if mode == "AUTO.TAKEOFF":
            if not self.armed:
                return DENIED
            self._start_takeoff(self.params["MIS_TAKEOFF_ALT"])
            return ACCEPTED
        self._set_mode(mode, "command")
        return ACCEPTED

    def _stream_ok(self) -> bool:
        ts = self.sp_times_us
        return (len(ts) == STREAM_COUNT and ts[-1] - ts[0] < STREAM_WINDOW_US
                and self.t_us - ts[-1] <= STREAM_FRESH_US)

    def _start_takeoff(self, alt_m: float) -> None:
        self.takeoff_target_d = self.home_ned[2] - alt_m
        if self.px4 and self.takeoff_target_d > self.pos[2]:
            # PX4 navigator: "Already higher than takeoff altitude (not descending)".
            self.takeoff_target_d = self.pos[2]
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Already higher than takeoff altitude")
        self.takeoff_ne = (self.pos[0], self.pos[1])
        if self.px4:
            self._set_mode("AUTO.TAKEOFF", "takeoff")
        else:
            self.guided_takeoff = True
            self.setpoint = None
        self._event("takeoff", alt_m=alt_m)

    # ------------------------------------------------------------------ handlers
    def _for_us(self, msg, comp: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, SYSID) or (comp and tc not in (0, COMPID)):
            self.count("rx_other_target")
            return False
        return True

    def _on_heartbeat(self, msg) -> None:
        self.count("rx_heartbeat")

    def _on_command_long(self, msg) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, p)

    def _on_command_int(self, msg) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, msg.command, p)

    def _command(self, msg, cmd: int, p: tuple) -> None:
        self.count("rx_command")
        res = UNSUPPORTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            res = self._cmd_arm(p)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            res = self._cmd_set_mode(p)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            res = self._cmd_takeoff(p)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(M.land_mode(self.flavour), "command")
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode(M.rtl_mode(self.flavour), "command")
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            res = self._cmd_request_message(p[0])
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(self._msg_autopilot_version())
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            self._send(self._msg_home_position())
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            res = self._cmd_message_interval(p[0], p[1])
        self._ack(msg, cmd, res)

    def _cmd_arm(self, p: tuple) -> int:
        arm, force = p[0], p[1]
        if not math.isfinite(arm) or arm not in (0.0, 1.0):
            return DENIED
        if arm == 1.0:
            if self.armed:
                return ACCEPTED
            if self.scenario.faults.deny_arming:
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Preflight Fail: arming denied (fault)")
                return DENIED if self.px4 else FAILED
            if not self.ready_to_arm:
                self._statustext(mavlink.MAV_SEVERITY_WARNING, "Arming denied: not ready (estimator)")
                return TEMP_REJECTED
            beh = M.behaviour(self.flavour, self.mode)
            if beh in ("land", "rtl") or self.mode in ("AUTO.MISSION", "AUTO"):
                self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Arming denied in {self.mode}")
                return DENIED if self.px4 else FAILED
            if beh == "offboard" and not self._stream_ok():
                return DENIED
            self.armed = True
            self.flown_since_arm = False
            self.ground_since_us = self.t_us
            # Home is where the vehicle arms, as on PX4 and ArduPilot: RTL returns there.
            self.home_ned = (self.pos[0], self.pos[1], self.home_ned[2])
            self._send(self._msg_home_position())
            self._event("armed")
            self._statustext(mavlink.MAV_SEVERITY_INFO, "Armed")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.in_air and force != 21196.0:
            return DENIED if self.px4 else FAILED
        self._disarm("command")
        return ACCEPTED

    def _disarm(self, cause: str) -> None:
        self.armed = False
        self._event("disarmed", cause=cause)
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"Disarmed ({cause})")

    def _cmd_set_mode(self, p: tuple) -> int:
        base, main, sub = p[0], p[1], p[2]
        if not all(math.isfinite(v) for v in (base, main)):
            return DENIED
        if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        if self.px4:
            if not math.isfinite(sub):
                sub = 0.0
            if not (0 <= main < 256 and 0 <= sub < 256):
                return DENIED
            return self._request_mode(M.px4_mode_from(int(main), int(sub)))
        return self._request_mode(M.APM_BY_NUMBER.get(int(main)) if main == int(main) else None)

    def _on_set_mode(self, msg) -> None:
        if not self._for_us(msg, comp=False):
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            res = UNSUPPORTED
        elif self.px4:
            res = self._request_mode(M.px4_mode_from_custom(msg.custom_mode))
        else:
            res = self._request_mode(M.APM_BY_NUMBER.get(msg.custom_mode))
        self._ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, res)

    def _cmd_takeoff(self, p: tuple) -> int:
        alt = p[6]
        if self.px4:
            if not self.armed:
                self._statustext(mavlink.MAV_SEVERITY_WARNING, "Takeoff denied: disarmed")
                return DENIED
            # PX4 takes param7 as AMSL altitude; NaN means MIS_TAKEOFF_ALT.
            rel = self.params["MIS_TAKEOFF_ALT"] if math.isnan(alt) else alt - self.scenario.home.alt_m
        else:
            if self.mode != "GUIDED":
                self._statustext(mavlink.MAV_SEVERITY_WARNING, "Takeoff needs GUIDED")
                return FAILED
            if not self.armed:
                return FAILED
            if self.in_air:
                # Copter Mode::do_user_takeoff: "can't takeoff again!" once off the ground.
                self._statustext(mavlink.MAV_SEVERITY_WARNING, "Takeoff refused: already flying")
                return FAILED
            rel = self.params["PILOT_TKOFF_ALT"] / 100.0 if (math.isnan(alt) or alt == 0) else alt
        if not (0.3 <= rel <= 120.0):  # also refuses +-inf
            return DENIED
        self._start_takeoff(rel)
        return ACCEPTED

    def _cmd_request_message(self, mid: float) -> int:
        if not math.isfinite(mid):
            return DENIED
        name = self._msg_names.get(int(mid))
        if name is None or name == "TIMESYNC" or (name in ("WIND", "WIND_COV") and name not in self.streams):
            return UNSUPPORTED
        m = self._builders[name]()
        if m is not None:
            self._send(m)
        return ACCEPTED

    def _cmd_message_interval(self, mid: float, interval_us: float) -> int:
        if not (math.isfinite(mid) and math.isfinite(interval_us)):
            return DENIED
        name = self._msg_names.get(int(mid))
        if name is None or name not in self.streams:
            return UNSUPPORTED  # not a stream of this flavour (e.g. WIND on PX4)
        if interval_us == -1:
            period = None
        elif interval_us == 0:
            period = self.default_period_us.get(name, 1_000_000)
        elif 1000 <= interval_us <= 60e6:
            period = int(interval_us)
        else:
            return DENIED
        self.streams[name] = [period, self.t_us]
        self._next_due_us = self.t_us
        return ACCEPTED

    def _on_setpoint(self, msg) -> None:
        if not self._for_us(msg):
            return
        if msg.coordinate_frame not in SETPOINT_FRAMES:
            self.count("rx_setpoint_bad_frame")
            return
        m = msg.type_mask
        raw = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate)
        used = (not m & IGNORE_PX, not m & IGNORE_PY, not m & IGNORE_PZ, not m & IGNORE_VX,
                not m & IGNORE_VY, not m & IGNORE_VZ, not m & IGNORE_YAW, not m & IGNORE_YAW_RATE)
        if any(u and not math.isfinite(v) for u, v in zip(used, raw, strict=True)):
            self.count("rx_setpoint_nonfinite")
            return
        if any(u and abs(v) > 1e6 for u, v in zip(used[:6], raw[:6], strict=True)):
            self.count("rx_setpoint_out_of_range")
            return
        if not self.px4 and self.mode != "GUIDED":
            self.count("rx_setpoint_not_guided")  # ArduPilot ignores targets outside GUIDED
            return
        frame = msg.coordinate_frame
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        px = [raw[i] if used[i] else None for i in range(3)]
        vx = [raw[i + 3] if used[i + 3] else None for i in range(3)]
        if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD):
            # Velocity in body axes (forward, right, down) rotated by yaw.
            if vx[0] is not None or vx[1] is not None:
                f, r = vx[0] or 0.0, vx[1] or 0.0
                vx[0], vx[1] = f * c - r * s, f * s + r * c
        if frame in (FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD) and (px[0] is not None or px[1] is not None):
            # A body axis not given is a zero offset: both NED axes get a target (forward-only
            # at yaw 90 deg is a target due east of here).
            f, r = px[0] or 0.0, px[1] or 0.0
            px[0], px[1] = self.pos[0] + f * c - r * s, self.pos[1] + f * s + r * c
        if frame in (FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD, FRAME_LOCAL_OFFSET_NED) and px[2] is not None:
            px[2] = self.pos[2] + px[2]
        if frame == FRAME_LOCAL_OFFSET_NED:
            for i in range(2):
                if px[i] is not None:
                    px[i] = self.pos[i] + px[i]
        yaw = msg.yaw if used[6] else None
        yaw_rate = msg.yaw_rate if used[7] else None
        self.setpoint = Setpoint(tuple(px), tuple(vx), yaw, yaw_rate, self.t_us)
        self.sp_times_us.append(self.t_us)
        self.last_sp_us = self.t_us
        self.guided_timed_out = False
        if not self.px4 and self.guided_takeoff:
            self.guided_takeoff = False  # ArduPilot: a new target ends the guided take-off
            self.takeoff_target_d = None
        self.count("rx_setpoint")
        self._echo(msg.time_boot_ms)

    def echo_ms(self, msg) -> int | None:
        """Vehicle time (ms) a client message echoes, if any (for lockstep), never beyond now."""
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return None  # not for us: ignored by the vehicle, so not a clock echo either
            t = int(msg.time_boot_ms)
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC and msg.tc1 != 0 and 0 < msg.ts1 <= self.t_us * 1000:
            t = int(msg.ts1 // 1_000_000)
        else:
            return None
        t = min(t, self.time_boot_ms)
        return t if t > 0 else None

    def _echo(self, t_ms: int) -> None:
        """Client echoed vehicle time ``t_ms`` (lockstep clock); never beyond our own time."""
        t_ms = min(int(t_ms), self.time_boot_ms)
        if t_ms > 0 and (self.last_echo_ms is None or t_ms > self.last_echo_ms):
            self.last_echo_ms = t_ms

    def _on_ping(self, msg) -> None:
        # A ping request (target 0/0) is answered to its sender with the same seq/time.
        if msg.target_system == 0 and msg.target_component == 0:
            self._send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                            msg.get_srcComponent()))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            # A request: answer with our (sim) time in ns.
            self._send(self.mav.timesync_encode(self.t_us * 1000, msg.ts1))
        else:
            # An answer to our request: ts1 is our own time in ns, echoed.
            if 0 < msg.ts1 <= self.t_us * 1000:
                self._echo(msg.ts1 // 1_000_000)

    def _on_param_read(self, msg) -> None:
        if not self._for_us(msg):
            return
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
        else:
            name = _param_name(msg.param_id)
        if name is None or name not in self.params:
            self.count("rx_param_unknown")
            return
        self._send(self._msg_param(name))

    def _on_param_list(self, msg) -> None:
        if not self._for_us(msg):
            return
        for name in self.params.names():
            self._send(self._msg_param(name))

    def _on_param_set(self, msg) -> None:
        if not self._for_us(msg):
            return
        name = _param_name(msg.param_id)
        if name is None or name not in self.params:
            self.count("rx_param_unknown")
            return
        ok, reason = self.params.set(name, msg.param_value)
        if not ok:
            self.count("rx_param_rejected")
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{name}: {reason}"[:50])
        else:
            self._event("param_set", param=name, value=self.params[name])
        # Answer with the value now in force (unchanged if refused), as PX4/ArduPilot do.
        self._send(self._msg_param(name))

    # ------------------------------------------------------------------ timing rules
    def _faults(self) -> None:
        f = self.scenario.faults
        up = self.link_up
        if up != self.link_was_up:
            self._event("link_drop_end" if up else "link_drop_start")
            self.link_was_up = up
        mt = f.mode_takeover
        if mt is not None and not self.takeover_done and self.t_s >= mt.at_s:
            self.takeover_done = True
            mode = M.GENERIC[self.flavour][mt.mode]
            self._event("mode_takeover", mode=mode)
            self._set_mode(mode, "takeover")
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"RC override: {mode}")

    def _timing_rules(self) -> None:
        beh = M.behaviour(self.flavour, self.mode)
        if beh == "offboard":
            loss_us = self.params["COM_OF_LOSS_T"] * 1e6
            if self.last_sp_us is None or self.t_us - self.last_sp_us > loss_us:
                self._event("offboard_loss_failsafe",
                            last_setpoint_t_s=None if self.last_sp_us is None else self.last_sp_us * 1e-6,
                            timeout_s=self.params["COM_OF_LOSS_T"])
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: offboard lost, holding")
                self._set_mode("AUTO.LOITER", "offboard_loss")
        elif beh == "guided" and self.setpoint is not None and self.setpoint.has_velocity \
                and not self.guided_timed_out:
            if self.t_us - self.setpoint.t_us > self.params["GUID_TIMEOUT"] * 1e6:
                self.guided_timed_out = True
                self.hold_ned = list(self.pos)
                self.braking = True
                self._event("guided_timeout", last_setpoint_t_s=self.setpoint.t_us * 1e-6,
                            timeout_s=self.params["GUID_TIMEOUT"])
                self._statustext(mavlink.MAV_SEVERITY_WARNING, "Guided velocity timeout: stopping")
        # Auto-disarm on the ground.
        if self.armed and self.on_ground:
            if self.px4:
                delay = self.params["COM_DISARM_LAND"] if self.flown_since_arm else \
                    self.params["COM_DISARM_PRFLT"]
            else:
                delay = 1.0 if (self.flown_since_arm and beh == "land") else self.params["DISARM_DELAY"]
            if delay > 0 and self.t_us - self.ground_since_us > delay * 1e6:
                self._event("auto_disarm", after_s=delay)
                self._disarm("auto")

    # ------------------------------------------------------------------ physics
    def _velocity_target(self) -> tuple[float, float, float]:
        """Commanded NED velocity of the active mode, before limits."""
        beh = M.behaviour(self.flavour, self.mode)
        tau = self.params.position_tau_s
        p = self.pos
        if beh == "takeoff" or (beh == "guided" and self.guided_takeoff):
            tn, te = self.takeoff_ne
            td = self.takeoff_target_d
            if td is None:
                td = p[2]
            vd = (td - p[2]) / tau
            vd = max(-self.params.takeoff_speed_m_s, min(vd, self.params.max_descent_m_s))
            if abs(td - p[2]) < 0.1:
                self._event("takeoff_complete", alt_m=-td)
                if self.px4:
                    self._set_mode("AUTO.LOITER", "takeoff_complete")
                else:
                    self.guided_takeoff = False
                    self.setpoint = Setpoint((tn, te, td), (None, None, None), None, None, self.t_us)
                self.hold_ned = [tn, te, td]
                self.braking = False
            return ((tn - p[0]) / tau, (te - p[1]) / tau, vd)
        if beh == "land":
            ln, le = self.land_ne
            return ((ln - p[0]) / tau, (le - p[1]) / tau, self.params.land_speed_m_s)
        if beh == "rtl":
            hn, he, hd = self.home_ned
            rtl_d = hd - self.params.rtl_alt_m
            if self.rtl_phase == "climb":
                if p[2] <= rtl_d + 0.1 or self.on_ground and not self.armed:
                    self.rtl_phase = "return"
                    self.hold_ned[2] = min(p[2], rtl_d)
                return ((self.hold_ned[0] - p[0]) / tau, (self.hold_ned[1] - p[1]) / tau,
                        max(-self.params.max_climb_m_s, (rtl_d - p[2]) / tau))
            if self.rtl_phase == "return":
                dn, de = hn - p[0], he - p[1]
                if math.hypot(dn, de) < 0.3:
                    self.rtl_phase = "land"
                    self.land_ne = (hn, he)
                return (dn / tau, de / tau, (self.hold_ned[2] - p[2]) / tau)
            return ((hn - p[0]) / tau, (he - p[1]) / tau, self.params.land_speed_m_s)
        if beh in ("offboard", "guided") and self.setpoint is not None and not (
                beh == "guided" and self.guided_timed_out):
            sp = self.setpoint
            v = [0.0, 0.0, 0.0]
            for i in range(3):
                pi, vi = sp.pos[i], sp.vel[i]
                if pi is not None:
                    v[i] = (pi - p[i]) / tau + (vi or 0.0)
                elif vi is not None:
                    v[i] = vi
            return v[0], v[1], v[2]
        if self.braking:
            v = self.vel
            if v[0] * v[0] + v[1] * v[1] + v[2] * v[2] > 0.05 ** 2:
                return 0.0, 0.0, 0.0
            self.braking = False
            self.hold_ned = list(p)
        h = self.hold_ned
        return ((h[0] - p[0]) / tau, (h[1] - p[1]) / tau, (h[2] - p[2]) / tau)

    def _physics(self, dt: float) -> None:
        p, v = self.pos, self.vel
        pr = self.params
        if not self.armed:
            self.acc = [0.0, 0.0, 0.0]
            if self.on_ground:
                self.vel = [0.0, 0.0, 0.0]
                self.yaw_rate_rad_s = 0.0
                return
            # Disarmed in the air: motors off, it falls.
            v[0] *= 0.98
            v[1] *= 0.98
            v[2] = min(v[2] + GRAVITY_M_S2 * dt, 10.0)
        else:
            tn, te, td = self._velocity_target()
            # Limits: horizontal speed, climb and descent rates.
            h = math.hypot(tn, te)
            vmax = pr.max_speed_m_s
            if h > vmax:
                tn, te = tn * vmax / h, te * vmax / h
            td = max(-pr.max_climb_m_s, min(td, pr.max_descent_m_s))
            if self.on_ground and td >= 0:
                # Sitting on the ground: no sliding, no thrust.
                self.vel = [0.0, 0.0, 0.0]
                self.acc = [0.0, 0.0, 0.0]
                self._yaw(dt)
                return
            # First-order response, acceleration clipped to max_accel.
            k = 1.0 / pr.velocity_tau_s
            a = [(tn - v[0]) * k, (te - v[1]) * k, (td - v[2]) * k]
            an = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
            amax = pr.max_accel_m_s2
            if an > amax:
                s = amax / an
                a = [a[0] * s, a[1] * s, a[2] * s]
            # Exact for a first-order lag when not clipped, never overshoots the target.
            if an <= amax:
                f = 1.0 - math.exp(-dt * k)
                a = [(tn - v[0]) * f / dt, (te - v[1]) * f / dt, (td - v[2]) * f / dt]
            v[0] += a[0] * dt
            v[1] += a[1] * dt
            v[2] += a[2] * dt
            self.acc = a
            self._yaw(dt)
        p[0] += v[0] * dt
        p[1] += v[1] * dt
        p[2] += v[2] * dt
        ground = self.home_ned[2]
        if p[2] >= ground:
            p[2] = ground
            if not self.on_ground:
                self.on_ground = True
                self.ground_since_us = self.t_us
                self._event("touchdown", speed_m_s=round(v[2], 3))
            v[0] = v[1] = 0.0
            v[2] = min(v[2], 0.0)
        elif self.on_ground and p[2] < ground - 0.02:
            self.on_ground = False
            self.flown_since_arm = True
            self._event("liftoff")

    def _yaw(self, dt: float) -> None:
        sp = self.setpoint
        beh = M.behaviour(self.flavour, self.mode)
        rate = 0.0
        rmax = math.radians(self.params.max_yaw_rate_deg_s)
        if beh in ("offboard", "guided") and sp is not None:
            if sp.yaw_rad is not None:
                err = (sp.yaw_rad - self.yaw_rad + math.pi) % (2 * math.pi) - math.pi
                rate = err / 0.3
            elif sp.yaw_rate_rad_s is not None:
                rate = sp.yaw_rate_rad_s
        rate = max(-rmax, min(rate, rmax))
        self.yaw_rate_rad_s = rate
        self.yaw_rad = (self.yaw_rad + rate * dt + math.pi) % (2 * math.pi) - math.pi

    def _battery(self, dt: float) -> None:
        b = self.scenario.battery
        if self.armed:
            self.battery_pct = max(0.0, self.battery_pct - b.drain_pct_per_s * dt)
        if not self.battery_low_sent and self.battery_pct <= b.low_pct:
            self.battery_low_sent = True
            self._event("battery_low", pct=round(self.battery_pct, 2))
            self._statustext(mavlink.MAV_SEVERITY_WARNING, "Low battery")
        if not self.battery_critical_sent and self.battery_pct <= b.critical_pct and self.armed:
            self.battery_critical_sent = True
            self._event("battery_critical", pct=round(self.battery_pct, 2))
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Battery critical: landing")
            if self.in_air:
                self._set_mode(M.land_mode(self.flavour), "battery_critical")

    def _wind_estimator(self, dt: float) -> None:
        """Low-pass of the wind at the vehicle; turbulence held for the plume's advection step,
        the mean part for the plume's step."""
        if self.t_us >= self._turb_next_us:
            mn, me = self.world.mean_wind_ned(self.t_s)
            wn, we = self.world.wind_at_vehicle_ned(self.t_s)
            self._turb_ne = (wn - mn, we - me)
            self._turb_next_us = self.t_us + int(self.scenario.world.plume.advection_step_s * 1e6)
        # The mean wind as the plume sees it (held over a plume step, world.dt_s).
        mn, me = self.world.mean_ne
        tau = self.scenario.sensors.wind_smoothing_tau_s
        a = 1.0 if tau <= 0 else 1.0 - math.exp(-dt / tau)
        self.wind_lp_ne[0] += a * (mn + self._turb_ne[0] - self.wind_lp_ne[0])
        self.wind_lp_ne[1] += a * (me + self._turb_ne[1] - self.wind_lp_ne[1])

    def wind_estimate_ne(self) -> tuple[float, float]:
        """One noisy wind estimate sample (north, east), m/s, where the air blows TO."""
        s = self.scenario.sensors.wind_noise_m_s
        n, e = self.wind_lp_ne
        if s > 0:
            dn, de = self._sensor_rng.normal(0.0, s, 2)
            n, e = n + float(dn), e + float(de)
        return n, e

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self) -> None:
        t = self.t_us
        nxt = None
        for name, st in self.streams.items():
            period = st[0]
            if period is None:
                continue
            if t >= st[1]:
                m = self._builders[name]()
                if m is not None:
                    self._send(m)
                st[1] += period
                if st[1] <= t:
                    st[1] = t + period
            if nxt is None or st[1] < nxt:
                nxt = st[1]
        self._next_due_us = nxt if nxt is not None else t + 1_000_000

    def _landed_state(self) -> int:
        if self.on_ground:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        beh = M.behaviour(self.flavour, self.mode)
        if beh == "takeoff" or self.guided_takeoff:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if beh == "land" or (beh == "rtl" and self.rtl_phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _msg_heartbeat(self):
        beh = M.behaviour(self.flavour, self.mode)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if beh != "hold" or self.mode in ("AUTO.LOITER", "LOITER", "POSCTL", "POSHOLD", "BRAKE"):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if beh in ("takeoff", "land", "rtl") or self.mode.startswith("AUTO"):
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.t_s < self.scenario.vehicle.prearm_delay_s:
            status = mavlink.MAV_STATE_BOOT
        ap = mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, ap, base,
                                         M.custom_mode(self.flavour, self.mode), status, 3)

    def _battery_voltage_v(self) -> float:
        b = self.scenario.battery
        return b.voltage_empty_v + (b.voltage_full_v - b.voltage_empty_v) * self.battery_pct / 100.0

    def _msg_sys_status(self):
        health = _SENSORS | _PREARM
        if self.t_s < self.scenario.vehicle.prearm_delay_s:
            health &= ~_ESTIMATOR
        if not self.ready_to_arm:
            health &= ~_PREARM
        present = _SENSORS | _PREARM
        mv = int(self._battery_voltage_v() * 1000)
        current_ca = 1500 if self.armed else 50
        return self.mav.sys_status_encode(present, present, health, 200, mv, current_ca,
                                          int(round(self.battery_pct)), 0, 0, 0, 0, 0, 0)

    def _msg_battery(self):
        mv = int(self._battery_voltage_v() * 1000)
        cells = [mv] + [65535] * 9
        return self.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                              mavlink.MAV_BATTERY_TYPE_LIPO, 2500, cells,
                                              1500 if self.armed else 50, -1, -1,
                                              int(round(self.battery_pct)))

    def _msg_extended_sys_state(self):
        # A quadrotor is not a VTOL: vtol_state UNDEFINED (as PX4 sends for multicopters).
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed_state())

    def _msg_attitude(self):
        # Tilt from the horizontal acceleration in body axes (small-angle multicopter).
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        af = self.acc[0] * c + self.acc[1] * s
        ar = -self.acc[0] * s + self.acc[1] * c
        pitch = -math.atan2(af, GRAVITY_M_S2)
        roll = math.atan2(ar, GRAVITY_M_S2)
        return self.mav.attitude_encode(self.time_boot_ms, roll, pitch, self.yaw_rad, 0.0, 0.0,
                                        self.yaw_rate_rad_s)

    def _msg_local_position(self):
        p, v = self.pos, self.vel
        return self.mav.local_position_ned_encode(self.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def latlon(self, north_m: float, east_m: float) -> tuple[float, float]:
        h = self.scenario.home
        lat = h.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = h.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))))
        return lat, lon

    def _msg_global_position(self):
        p, v = self.pos, self.vel
        lat, lon = self.latlon(p[0], p[1])
        alt_mm = int(round((self.scenario.home.alt_m - p[2]) * 1000))
        hdg = int(round(math.degrees(self.yaw_rad) % 360.0 * 100)) % 36000
        return self.mav.global_position_int_encode(
            self.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm,
            int(round(-p[2] * 1000)), _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)

    def _msg_gps_raw(self):
        p = self.pos
        lat, lon = self.latlon(p[0], p[1])
        fix = 3 if self.t_s >= self.scenario.vehicle.prearm_delay_s else 0
        vel = int(round(math.hypot(self.vel[0], self.vel[1]) * 100))
        cog = int(round(math.degrees(math.atan2(self.vel[1], self.vel[0])) % 360 * 100)) % 36000
        return self.mav.gps_raw_int_encode(self.t_us, fix, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                           int(round((self.scenario.home.alt_m - p[2]) * 1000)),
                                           80, 120, min(vel, 65534), cog, 14)

    def _msg_home_position(self):
        h = self.scenario.home
        lat, lon = self.latlon(self.home_ned[0], self.home_ned[1])
        hn, he, hd = self.home_ned
        return self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                             int(round((h.alt_m - hd) * 1000)), hn,
                                             he, hd, [1.0, 0.0, 0.0, 0.0],
                                             0.0, 0.0, 0.0, self.t_us)

    def _msg_wind_cov(self):
        f = self.scenario.faults
        if f.wind_silent_after_s is not None and self.t_s >= f.wind_silent_after_s:
            return None
        n, e = self.wind_estimate_ne()
        s = self.scenario.sensors.wind_noise_m_s
        alt = self.scenario.home.alt_m - self.pos[2]
        return self.mav.wind_cov_encode(self.t_us, n, e, 0.0, s, 0.0, alt, s, 0.0)

    def _msg_wind(self):
        f = self.scenario.faults
        if f.wind_silent_after_s is not None and self.t_s >= f.wind_silent_after_s:
            return None
        n, e = self.wind_estimate_ne()
        # ArduPilot: direction the wind comes FROM, degrees.
        direction = math.degrees(math.atan2(-e, -n)) % 360.0
        return self.mav.wind_encode(direction, math.hypot(n, e), 0.0)

    def _msg_odor(self):
        f = self.scenario.faults
        if f.odor_silent_after_s is not None and self.t_s >= f.odor_silent_after_s:
            return None
        return self.mav.named_value_float_encode(self.time_boot_ms, b"ODOR", self.odor_now())

    def _msg_timesync_request(self):
        return self.mav.timesync_encode(0, self.t_us * 1000)

    def _msg_autopilot_version(self):
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
        if self.px4:
            sw = (1 << 24) | (14 << 16) | (0 << 8) | 255
        else:
            sw = (4 << 24) | (5 << 16) | (0 << 8) | 255
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 0x504C554D45 + self.seed)

    def _msg_param(self, name: str):
        return self.mav.param_value_encode(name.encode(), float(self.params[name]),
                                           mavlink.MAV_PARAM_TYPE_REAL32, len(self.params),
                                           self.params.index(name))


def _param_name(raw) -> str | None:
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("ascii")
        except UnicodeDecodeError:
            return None
    if not isinstance(raw, str):
        return None
    return raw.split("\x00", 1)[0]


def _i16(v: float) -> int:
    return max(-32767, min(32767, int(round(v))))
