"""Command handling: every MAVLink message a client sends, decoded into mode-machine
requests, setpoints, parameter and telemetry changes, each answered as PX4/ArduPilot do.

Invalid or foreign input changes nothing (counted in ``Outputs.counters``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl import attitude_target, intervals
from sim.sitl import modes as M
from sim.sitl.calibration import Calibration
from sim.sitl.kinematics import KinematicState
from sim.sitl.mission_protocol import MissionProtocol
from sim.sitl.mode_machine import ACCEPTED, DENIED, FAILED, TEMP_REJECTED, UNSUPPORTED, ModeMachine, Setpoint
from sim.sitl.modes import FlavourMode
from sim.sitl.nav_commands import NavCommands
from sim.sitl.outputs import COMPID, SYSID, Outputs, SimClock
from sim.sitl.params import ParamTable
from sim.sitl.scenario import Scenario
from sim.sitl.telemetry import TelemetryStreams

if TYPE_CHECKING:
    from sim.sitl.component_metadata import ComponentMetadata
    from sim.sitl.failure_injection import FailureInjection

# SET_POSITION_TARGET type_mask bits.
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED = mavlink.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED
FRAME_BODY_FRD = 12
SETPOINT_FRAMES = (
    FRAME_LOCAL_NED,
    FRAME_LOCAL_OFFSET_NED,
    FRAME_BODY_NED,
    FRAME_BODY_OFFSET_NED,
    FRAME_BODY_FRD,
)
FORCE_DISARM = 21196.0
_TARGET_MSG_IDS = (
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
)

# Errors a handler may raise on hostile input; never crash, count instead.
HANDLER_ERRORS = (ValueError, TypeError, OverflowError, AttributeError, KeyError, IndexError)


class CommandHandler:
    def __init__(
        self,
        flavour: str,
        scenario: Scenario,
        state: KinematicState,
        machine: ModeMachine,
        telemetry: TelemetryStreams,
        params: ParamTable,
        clock: SimClock,
        out: Outputs,
        mission: MissionProtocol | None = None,
        protocols: tuple = (),
    ) -> None:
        self.flavour = flavour
        self.mission = mission
        self.protocols = tuple(p for p in (mission, *protocols) if p is not None)
        self.px4 = flavour == M.PX4
        self.scenario = scenario
        self.s = state
        self.machine = machine
        self.tm = telemetry
        self.params = params
        self.clock = clock
        self.out = out
        self.nav = NavCommands(flavour, scenario, state, machine, telemetry, mission)
        self.calibration = Calibration(flavour, out, clock, state)
        # The autopilot's FailureInjection (MAV_CMD_INJECT_FAILURE).
        self.failures: FailureInjection | None = None
        # The autopilot's ComponentMetadata (REQUEST_MESSAGE of COMPONENT_METADATA/_INFORMATION).
        self.metadata: ComponentMetadata | None = None
        self.last_echo_ms: int | None = None  # newest vehicle time_boot_ms the client echoed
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
            mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_attitude_target,
        }
        if not self.px4:  # PX4 does not handle the deprecated REQUEST_DATA_STREAM
            self._handlers[mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM] = self._on_request_data_stream

    def handle(self, msg) -> None:
        """Process one decoded MAVLink message."""
        out = self.out
        if not out.link_up:
            out.count("rx_dropped_link")
            return
        if msg is None or msg.get_type() == "BAD_DATA":
            out.count("rx_bad")
            return
        h = self._handlers.get(msg.get_msgId())
        for proto in self.protocols if h is None else ():
            if msg.get_msgId() in proto.msg_ids:
                h = proto.handle
                break
        if h is None:
            out.count("rx_ignored")
            return
        try:
            h(msg)
        except HANDLER_ERRORS as e:
            # Counted so tests can prove no handler is broken.
            out.count("handler_errors")
            out.note(f"handler error {type(e).__name__}: {e}")

    # ------------------------------------------------------------------ lockstep echoes
    def echo_ms(self, msg) -> int | None:
        """Vehicle time (ms) a client message echoes, if any (for lockstep), never beyond now."""
        mid = msg.get_msgId()
        now_ms = self.clock.time_boot_ms
        if mid in _TARGET_MSG_IDS:
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return None  # not for us: ignored by the vehicle, so not a clock echo either
            t = int(msg.time_boot_ms)
        elif (
            mid == mavlink.MAVLINK_MSG_ID_TIMESYNC and msg.tc1 != 0 and 0 < msg.ts1 <= self.clock.t_us * 1000
        ):
            t = int(msg.ts1 // 1_000_000)
        else:
            return None
        t = min(t, now_ms)
        return t if t > 0 else None

    def _echo(self, t_ms: int) -> None:
        """Client echoed vehicle time ``t_ms`` (lockstep clock); never beyond our own time."""
        t_ms = min(int(t_ms), self.clock.time_boot_ms)
        if t_ms > 0 and (self.last_echo_ms is None or t_ms > self.last_echo_ms):
            self.last_echo_ms = t_ms

    # ------------------------------------------------------------------ commands
    def _for_us(self, msg, comp: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, SYSID) or (comp and tc not in (0, COMPID)):
            self.out.count("rx_other_target")
            return False
        return True

    def _on_heartbeat(self, msg) -> None:
        self.out.count("rx_heartbeat")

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
        self.out.count("rx_command")
        res = UNSUPPORTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            res = self._cmd_arm(p)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            res = self._cmd_set_mode(p)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            res = self._cmd_takeoff(p)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self.machine.set_mode(M.land_mode(self.flavour), "command")
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.machine.set_mode(M.rtl_mode(self.flavour), "command")
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            res = self._cmd_request_message(p[0])
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.out.send(self.tm.autopilot_version())
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            self.out.send(self.tm.home_position())
            res = ACCEPTED
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            res = intervals.set_message_interval(self.tm, p[0], p[1])
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            res = intervals.get_message_interval(self.tm, self.out, p[0])
        elif cmd == mavlink.MAV_CMD_INJECT_FAILURE and self.failures is not None:
            res = self.failures.command(p)
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_CALIBRATION:
            res = self.calibration.command(p)
        elif cmd in self.nav.commands:
            res = self.nav.command(msg, cmd, p)
        self.out.ack(msg, cmd, res)

    def _cmd_arm(self, p: tuple) -> int:
        arm, force = p[0], p[1]
        if not math.isfinite(arm) or arm not in (0.0, 1.0):
            return DENIED
        if arm == 1.0:
            return self.machine.arm()
        return self.machine.disarm_request(force)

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
            return self._px4_set_mode(int(main), int(sub))
        return self.machine.request_mode(M.apm_mode_from_number(int(main)) if main == int(main) else None)

    def _px4_set_mode(self, main: int, sub: int) -> int:
        """PX4 Commander.cpp DO_SET_MODE: an unknown main mode changes nothing and is
        ACCEPTED; an unknown AUTO sub mode, and ACRO (it needs manual control), are
        TEMPORARILY_REJECTED; AUTO with sub mode 0 means AUTO.MISSION."""
        if main not in M.PX4_MAIN_MODES:
            return ACCEPTED
        if main == M.PX4_MAIN_ACRO:
            return TEMP_REJECTED
        if main == 4:
            mode = M.px4_mode_from(4, sub if sub > 0 else 4)  # sub 0: AUTO.MISSION
        else:
            mode = M.px4_mode_from(main, 0)  # a non-AUTO main mode ignores the sub mode
        return TEMP_REJECTED if mode is None else self.machine.request_mode(mode)

    def _on_set_mode(self, msg) -> None:
        if not self._for_us(msg, comp=False):
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            res = UNSUPPORTED
        elif self.px4:
            c = msg.custom_mode
            res = self._px4_set_mode((c >> 16) & 0xFF, (c >> 24) & 0xFF)
        else:
            res = self.machine.request_mode(M.apm_mode_from_number(msg.custom_mode))
        self.out.ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, res)

    def _cmd_takeoff(self, p: tuple) -> int:
        alt = p[6]
        st = self.s
        if self.px4:
            # PX4 Commander (NAV_TAKEOFF) only changes the mode, which UserModeIntention always
            # allows while disarmed: the vehicle takes off once armed.
            # PX4 takes param7 as AMSL altitude; NaN means MIS_TAKEOFF_ALT.
            min_rel = self.params["MIS_TAKEOFF_ALT"]
            rel = min_rel if math.isnan(alt) else alt - self.scenario.home.alt_m
            if math.isfinite(rel) and rel < min_rel:
                # navigator takeoff.cpp Takeoff::set_takeoff_position: raised to the minimum.
                if rel < min_rel - 0.1:
                    self.out.statustext(
                        mavlink.MAV_SEVERITY_CRITICAL, f"Using minimum takeoff altitude: {min_rel:.2f} m"
                    )
                rel = min_rel
        else:
            if self.machine.mode is not FlavourMode.GUIDED:
                self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Takeoff needs GUIDED")
                return FAILED
            if not st.armed:
                return FAILED
            if st.in_air:
                # Copter Mode::do_user_takeoff: "can't takeoff again!" once off the ground.
                self.out.statustext(mavlink.MAV_SEVERITY_WARNING, "Takeoff refused: already flying")
                return FAILED
            rel = self.params["PILOT_TKOFF_ALT"] / 100.0 if (math.isnan(alt) or alt == 0) else alt
        if not (0.3 <= rel <= 120.0):  # also refuses +-inf
            return DENIED
        self.machine.start_takeoff(rel)
        return ACCEPTED

    def _cmd_request_message(self, mid: float) -> int:
        if not math.isfinite(mid):
            return DENIED
        if self.metadata is not None and int(mid) in self.metadata.msg_ids:
            return self.metadata.request(int(mid))
        tm = self.tm
        name = tm.names_by_id.get(int(mid))
        if name is None or name == "TIMESYNC" or (name in ("WIND", "WIND_COV") and name not in tm.streams):
            return UNSUPPORTED
        m = tm.builders[name]()
        if m is not None:
            self.out.send(m)
        return ACCEPTED

    # ------------------------------------------------------------------ setpoints
    def _on_setpoint(self, msg) -> None:
        if not self._for_us(msg):
            return
        out = self.out
        if msg.coordinate_frame not in SETPOINT_FRAMES:
            out.count("rx_setpoint_bad_frame")
            return
        m = msg.type_mask
        raw = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate)
        used = (
            not m & IGNORE_PX,
            not m & IGNORE_PY,
            not m & IGNORE_PZ,
            not m & IGNORE_VX,
            not m & IGNORE_VY,
            not m & IGNORE_VZ,
            not m & IGNORE_YAW,
            not m & IGNORE_YAW_RATE,
        )
        if any(u and not math.isfinite(v) for u, v in zip(used, raw, strict=True)):
            out.count("rx_setpoint_nonfinite")
            return
        if any(u and abs(v) > 1e6 for u, v in zip(used[:6], raw[:6], strict=True)):
            out.count("rx_setpoint_out_of_range")
            return
        if not self.px4 and self.machine.mode is not FlavourMode.GUIDED:
            out.count("rx_setpoint_not_guided")  # ArduPilot ignores targets outside GUIDED
            return
        frame = msg.coordinate_frame
        pos = self.s.pos
        c, s = math.cos(self.s.yaw_rad), math.sin(self.s.yaw_rad)
        px: list = [raw[i] if used[i] else None for i in range(3)]  # float | None each
        vx = [raw[i + 3] if used[i + 3] else None for i in range(3)]
        if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD):
            # Velocity in body axes (forward, right, down) rotated by yaw.
            if vx[0] is not None or vx[1] is not None:
                f, r = vx[0] or 0.0, vx[1] or 0.0
                vx[0], vx[1] = f * c - r * s, f * s + r * c
        # ArduCopter handle_message_set_position_target_local_ned: a BODY_NED position is a
        # rotated offset from here, as BODY_OFFSET_NED is (PX4 takes it as local NED).
        offset_frames = (FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD) + (() if self.px4 else (FRAME_BODY_NED,))
        if frame in offset_frames and (px[0] is not None or px[1] is not None):
            # A body axis not given is a zero offset: both NED axes get a target (forward-only
            # at yaw 90 deg is a target due east of here).
            f, r = px[0] or 0.0, px[1] or 0.0
            px[0], px[1] = pos[0] + f * c - r * s, pos[1] + f * s + r * c
        if (frame in offset_frames or frame == FRAME_LOCAL_OFFSET_NED) and px[2] is not None:
            px[2] = pos[2] + px[2]
        if frame == FRAME_LOCAL_OFFSET_NED:
            for i in range(2):
                if px[i] is not None:
                    px[i] = pos[i] + px[i]
        elif frame not in offset_frames:
            # An absolute local target (LOCAL_NED; PX4's BODY_NED) is relative to the
            # estimator's origin (ArduCopter ModeGuided::set_destination, ABOVE_ORIGIN):
            # into the scenario's NED, which the modes fly in.
            o = self.tm.origin.ned_m
            px = [None if v is None else v + o[i] for i, v in enumerate(px)]
        yaw = msg.yaw if used[6] else None
        yaw_rate = msg.yaw_rate if used[7] else None
        self.machine.accept_setpoint(Setpoint(tuple(px), tuple(vx), yaw, yaw_rate, self.clock.t_us))
        out.count("rx_setpoint")
        self._echo(msg.time_boot_ms)

    def _on_attitude_target(self, msg) -> None:
        if not self._for_us(msg):
            return
        if not self.px4 and self.machine.mode is not FlavourMode.GUIDED:
            self.out.count("rx_attitude_not_guided")  # GCS_MAVLINK_Copter: in_guided_mode only
            return
        pr = self.params
        opts = int(pr["GUID_OPTIONS"]) if "GUID_OPTIONS" in pr else 0
        t_us = self.clock.t_us
        # Rates turn from the attitude target flown now (none outside OFFBOARD / GUIDED).
        steered = self.machine.behaviour in (M.Behaviour.OFFBOARD, M.Behaviour.GUIDED)
        timeout_us = None if self.px4 else int(pr["GUID_TIMEOUT"] * 1e6)
        prev = self.machine.attitude if steered else None
        q0 = attitude_target.start_q(prev, self.s.yaw_rad, t_us, timeout_us)
        at, outcome = attitude_target.decode(
            msg, self.px4, opts, pr.max_climb_m_s, pr.max_descent_m_s, t_us, q0, self.s.yaw_rate_rad_s
        )
        self.out.count(f"rx_attitude_target_{outcome}")
        if outcome == "stop":
            # ArduCopter mode_guided.init(true): the input is refused by stopping (hold here).
            here = Setpoint(tuple(self.s.pos), (None,) * 3, None, None, self.clock.t_us)
            self.machine.accept_setpoint(here)
        if at is not None:
            self.machine.accept_attitude(at)
            self._echo(msg.time_boot_ms)

    def _on_manual_control(self, msg) -> None:
        ok = self.machine.manual.handle(msg)
        self.out.count("rx_manual_control" if ok else "rx_manual_control_ignored")

    # ------------------------------------------------------------------ ping, timesync, params
    def _on_ping(self, msg) -> None:
        # A ping request (target 0/0) is answered to its sender with the same seq/time.
        if msg.target_system == 0 and msg.target_component == 0:
            self.out.send(
                self.out.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_timesync(self, msg) -> None:
        t_ns = self.clock.t_us * 1000
        if msg.tc1 == 0:
            # A request: answer with our (sim) time in ns.
            self.out.send(self.out.mav.timesync_encode(t_ns, msg.ts1))
        elif 0 < msg.ts1 <= t_ns:
            # An answer to our request: ts1 is our own time in ns, echoed.
            self._echo(msg.ts1 // 1_000_000)

    def _on_request_data_stream(self, msg) -> None:
        if self._for_us(msg):
            intervals.request_data_stream(self.tm, msg)

    def _on_param_read(self, msg) -> None:
        if not self._for_us(msg):
            return
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
        else:
            name = _param_name(msg.param_id)
        if name is None or name not in self.params:
            self.out.count("rx_param_unknown")
            return
        self.out.send(self.tm.param_value(name))

    def _on_param_list(self, msg) -> None:
        if not self._for_us(msg):
            return
        for name in self.params.names():
            self.out.send(self.tm.param_value(name))

    def _on_param_set(self, msg) -> None:
        if not self._for_us(msg):
            return
        name = _param_name(msg.param_id)
        if name is None or name not in self.params:
            self.out.count("rx_param_unknown")
            return
        res = self.params.set_from_wire(name, msg.param_value, msg.param_type)
        if res is None:
            # PX4 (mavlink_parameters.cpp): a type other than the parameter's is not answered.
            self.out.count("rx_param_type_mismatch")
            return
        ok, reason = res
        if not ok:
            self.out.count("rx_param_rejected")
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"{name}: {reason}"[:50])
        else:
            self.out.event("param_set", param=name, value=self.params[name])
        # Answer with the value now in force (unchanged if refused), as PX4/ArduPilot do.
        self.out.send(self.tm.param_value(name))


def _param_name(raw) -> str | None:
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("ascii")
        except UnicodeDecodeError:
            return None
    if not isinstance(raw, str):
        return None
    return raw.split("\x00", 1)[0]
