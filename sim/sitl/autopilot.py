"""The SITL autopilot core: a sans-I/O MAVLink vehicle stepped in simulation time.

``SitlAutopilot.handle(msg)`` takes one decoded MAVLink message, ``SitlAutopilot.step(dt_s)``
advances the vehicle, the world, the timers and the telemetry schedule by ``dt_s`` of sim
time, and ``take_outbox()`` returns the messages to send. No sockets, no wall clock, no
global randomness: the I/O loop (``sim.sitl.io_loop``) wraps it, tests step it directly.

This class only wires the parts together and keeps their order within a step:

* ``commands.CommandHandler``: every client message;
* ``mode_machine.ModeMachine``: modes (``modes.FlavourMode``), arming, take-off, setpoints and the
  timing rules (offboard loss, GUIDED timeout, auto-disarm), and what each mode flies;
* ``kinematics.Kinematics`` or ``multicopter.Multicopter`` (``vehicle.model``): the vehicle's
  motion (``kinematics.KinematicState``);
* ``battery.BatteryModel``, ``estimators.WindEstimator``, ``estimators.OdourSensor``;
* ``telemetry.TelemetryStreams``: message builders and stream schedule;
* ``outputs``: the sim clock (``t_us``, which every timing rule reads) and the outbox.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl import modes as M
from sim.sitl import param_pack
from sim.sitl.ap_follow import ApFollow
from sim.sitl.battery import BatteryModel
from sim.sitl.commands import CommandHandler
from sim.sitl.component_metadata import ComponentMetadata
from sim.sitl.estimators import OdourSensor, WindEstimator
from sim.sitl.failure_injection import FailureInjection
from sim.sitl.fence import Fence
from sim.sitl.flight_log import LOG_NAME, FlightLog
from sim.sitl.follow_target import FollowTarget
from sim.sitl.ftp import Ftp
from sim.sitl.kinematics import KinematicState
from sim.sitl.log_transfer import LogTransfer
from sim.sitl.mission_flight import MissionFlight
from sim.sitl.mission_protocol import Item, MissionProtocol
from sim.sitl.mode_machine import ModeMachine, Setpoint
from sim.sitl.modes import FlavourMode
from sim.sitl.multicopter import build_vehicle_model
from sim.sitl.outputs import COMPID, SYSID, Outputs, SimClock
from sim.sitl.params import ParamTable, build_params
from sim.sitl.scenario import Scenario
from sim.sitl.shell import Shell
from sim.sitl.streams import Stream, stream
from sim.sitl.telemetry import TelemetryStreams
from sim.sitl.truth import Truth
from sim.sitl.world import World

__all__ = ["COMPID", "SYSID", "SitlAutopilot"]


class SitlAutopilot:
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

    def __init__(
        self,
        scenario: Scenario,
        flavour: str = M.PX4,
        seed: int = 0,
        truth_sink: Callable[[dict], None] | None = None,
        lockstep_timesync: bool = False,
    ) -> None:
        if flavour not in M.FLAVOURS:
            raise ValueError(f"flavour must be one of {M.FLAVOURS}, got {flavour!r}")
        self.scenario = scenario
        self.flavour = flavour
        self.seed = int(seed)
        sensor_rng = self._wire_world(scenario, flavour, truth_sink)
        self._wire_vehicle(scenario, flavour, sensor_rng, lockstep_timesync)
        self._wire_mission(scenario, flavour)
        self._wire_services(scenario, flavour)
        self.takeover_done = False
        self.link_was_up = True
        self._truth_period_us = int(round(1e6 / scenario.truth_rate_hz))
        self._truth_next_us = 0
        self.truth.event(0.0, "boot", flavour=flavour, seed=self.seed, mode=self.mode.label)

    # ------------------------------------------------------------------ wiring (in this order)
    def _wire_world(
        self, scenario: Scenario, flavour: str, truth_sink: Callable[[dict], None] | None
    ) -> np.random.Generator:
        """The world (wind and plume), the parameters, the flight log and the truth, the sim
        clock and the outbox; the sensors' random generator (SeedSequence child 1)."""
        world_ss, sensor_ss = np.random.SeedSequence(self.seed).spawn(2)
        sensor_rng = np.random.default_rng(sensor_ss)
        self.world = World(scenario, np.random.default_rng(world_ss), sensor_rng)
        self.params: ParamTable = build_params(flavour, scenario)
        self.flight_log = FlightLog()

        def sink(rec: dict) -> None:
            self.flight_log.record(rec)
            if truth_sink is not None:
                truth_sink(rec)

        self.truth = Truth(scenario.radii_m, scenario.world.plume.source_height_m, sink)
        self.clock = SimClock()
        self.out = Outputs(self.clock, self.truth, scenario.faults.link_drop)
        self.step_us = int(round(scenario.step_s * 1e6))

        return sensor_rng

    def _wire_vehicle(
        self, scenario: Scenario, flavour: str, sensor_rng: np.random.Generator, lockstep_timesync: bool
    ) -> None:
        """The vehicle at its start, its battery, modes and motion, its wind and odour
        sensors, and the telemetry built from them."""
        sn, se, sd = (float(v) for v in scenario.vehicle_start_ned_m)
        yaw = (math.radians(scenario.vehicle_start_yaw_deg) + math.pi) % (2 * math.pi) - math.pi
        self.vehicle = KinematicState(
            pos=[sn, se, sd], yaw_rad=yaw, home_ned=(sn, se, 0.0), on_ground=sd >= -1e-6
        )
        self.battery = BatteryModel(scenario.battery, self.vehicle, self.out)
        self.modes = ModeMachine(
            flavour, scenario, self.vehicle, self.params, self.clock, self.out, lambda: self.battery.pct
        )
        self.kinematics = build_vehicle_model(
            flavour, scenario, self.vehicle, self.params, self.clock, self.out, self.world, self.seed
        )
        self.wind = WindEstimator(
            scenario,
            self.world,
            self.clock,
            sensor_rng,
            flavour=flavour,
            state=self.vehicle,
            estimate_rng=stream(self.seed, Stream.WIND_ESTIMATE),
            air_ne=_air_of(self.kinematics),
        )
        self.odour = OdourSensor(scenario, self.world, self.vehicle)
        self.telemetry = TelemetryStreams(
            flavour,
            scenario,
            self.seed,
            self.vehicle,
            self.modes,
            self.battery,
            self.wind,
            self.odour,
            self.params,
            self.clock,
            self.out,
            lockstep_timesync,
        )
        self.modes.on_armed = self._on_armed

    def _wire_mission(self, scenario: Scenario, flavour: str) -> None:
        """The mission, fence and rally stores, the mission flown, and the fence checked."""
        self.mission = MissionProtocol(flavour, self.clock, self.out, self._home_item)
        fl = MissionFlight(
            flavour, self.mission, self.vehicle, self.params, self.clock, self.out, scenario.home
        )
        fl.rtl_start, fl.rtl_velocity = self.modes.rtl_start, self.modes.rtl_target
        fl.request_rtl = lambda: self.modes.set_mode(M.rtl_mode(flavour), "mission")
        fl.cmds.on_home_changed = lambda: self.out.send(self.telemetry.home_position())  # DO_SET_HOME
        self.modes.mission = fl
        self.fence = Fence(
            flavour,
            self.mission,
            self.vehicle,
            self.params,
            self.out,
            fl.item_ne,
            self.modes.set_mode,
            self.modes.disarm,
        )
        self.mission.on_changed = self._on_store_changed
        self.modes.rtl_destination = self._rtl_destination
        self.telemetry.add_stream(
            "MISSION_CURRENT", mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, self.mission.mission_current, 1.0
        )

    def _wire_services(self, scenario: Scenario, flavour: str) -> None:
        """FTP, the log protocol, the shell, the follow modes, the failure injection and
        the command handler that reaches them all."""
        log_dir = "log" if flavour == M.PX4 else "logs"  # each SITL's log directory
        self.metadata = ComponentMetadata(flavour, self.params, self.clock, self.out)
        self.ftp = Ftp(
            flavour,
            self.out,
            {f"{log_dir}/{LOG_NAME}": self.flight_log.bytes, **self.metadata.files},
            lambda: self.clock.time_boot_ms,
            None if flavour == M.PX4 else self._param_pack,
        )
        self.log_transfer = LogTransfer(flavour, self.out, self.flight_log)
        self.shell = Shell(flavour, self.out, M.FLIGHT_SW_VERSION[M.PX4])
        # The follow modes: PX4's takes FOLLOW_TARGET as a protocol; ArduCopter's sees every message.
        self.ap_follow: ApFollow | None = None
        if flavour == M.PX4:
            self.modes.follow = FollowTarget(self.vehicle, self.params, self.clock, scenario.home)
        else:
            self.ap_follow = ApFollow(self.vehicle, self.params, self.clock, scenario.home, self.out)
            self.modes.follow = self.ap_follow
        self.commands = CommandHandler(
            flavour,
            scenario,
            self.vehicle,
            self.modes,
            self.telemetry,
            self.params,
            self.clock,
            self.out,
            self.mission,
            (self.ftp, self.log_transfer, self.shell, self.modes.follow if flavour == M.PX4 else None)
            + (self.telemetry.origin,),
        )
        self.failures = FailureInjection(
            flavour, self.params, self.out, self.clock, self.modes, self.telemetry, self.battery
        )
        self.commands.failures = self.failures
        self.commands.metadata = self.metadata

    # ------------------------------------------------------------------ state, read-only views
    @property
    def t_us(self) -> int:
        return self.clock.t_us

    @property
    def t_s(self) -> float:
        return self.clock.t_s

    @property
    def time_boot_ms(self) -> int:
        return self.clock.time_boot_ms

    @property
    def mode(self) -> FlavourMode:
        return self.modes.mode

    @property
    def pos(self) -> list[float]:
        return self.vehicle.pos

    @property
    def vel(self) -> list[float]:
        return self.vehicle.vel

    @property
    def yaw_rad(self) -> float:
        return self.vehicle.yaw_rad

    @property
    def armed(self) -> bool:
        return self.vehicle.armed

    @property
    def on_ground(self) -> bool:
        return self.vehicle.on_ground

    @property
    def in_air(self) -> bool:
        return self.vehicle.in_air

    @property
    def home_ned(self) -> tuple[float, float, float]:
        return self.vehicle.home_ned

    @property
    def setpoint(self) -> Setpoint | None:
        return self.modes.setpoint

    @property
    def last_sp_us(self) -> int | None:
        return self.modes.last_sp_us

    @property
    def battery_pct(self) -> float:
        return self.battery.pct

    @property
    def counters(self) -> dict[str, int]:
        return self.out.counters

    @property
    def statustexts(self) -> list[str]:
        """The newest STATUSTEXTs (at most ``outputs.STATUSTEXT_KEEP``), oldest first."""
        return list(self.out.statustexts)

    @property
    def streams(self) -> dict[str, list]:
        return self.telemetry.streams

    @property
    def last_echo_ms(self) -> int | None:
        return self.commands.last_echo_ms

    @property
    def link_up(self) -> bool:
        return self.out.link_up

    @property
    def ready_to_arm(self) -> bool:
        return self.modes.ready_to_arm

    # ------------------------------------------------------------------ public API
    def take_outbox(self) -> list:
        out, self.out.outbox = self.out.outbox, []
        return out

    def count(self, key: str, n: int = 1) -> None:
        self.out.count(key, n)

    def plume_xy(self) -> tuple[float, float]:
        return self.world.frame.to_plume(self.pos[0], self.pos[1])

    def latlon(self, north_m: float, east_m: float) -> tuple[float, float]:
        return self.telemetry.latlon(north_m, east_m)

    def odour_now(self) -> float:
        """Concentration the odour sensor sees now (plume state at ``world.t_s``)."""
        return self.odour.now()

    def wind_estimate_ne(self) -> tuple[float, float]:
        """One noisy wind estimate sample (north, east), m/s, where the air blows TO."""
        return self.wind.sample_ne()

    def echo_ms(self, msg) -> int | None:
        """Vehicle time (ms) a client message echoes, if any (for lockstep), never beyond now."""
        return self.commands.echo_ms(msg)

    def state_record(self) -> dict:
        x, y = self.plume_xy()
        return {
            "type": "state",
            "t_s": round(self.t_s, 6),
            "ned_m": [round(v, 4) for v in self.pos],
            "plume_xy_m": [round(x, 4), round(y, 4)],
            "vel_ned_m_s": [round(v, 4) for v in self.vel],
            "yaw_deg": round(math.degrees(self.yaw_rad), 2),
            "mode": self.mode.label,
            "armed": self.armed,
            "in_air": self.in_air,
            "odour": self.odour_now(),
            "battery_pct": round(self.battery_pct, 3),
        }

    def final_record(self, extra: dict | None = None) -> dict:
        info = {
            "flavour": self.flavour,
            "seed": self.seed,
            "final_ned_m": list(self.pos),
            "mode": self.mode.label,
            "armed": self.armed,
            "landed": self.on_ground,
            "counters": dict(self.counters),
        }
        if extra:
            info.update(extra)
        return self.truth.final(self.t_s, info)

    def _on_armed(self) -> None:
        """Home was just set where the vehicle arms: in the current local frame, and sent."""
        self.telemetry.origin.home_set()
        self.out.send(self.telemetry.home_position())

    def _on_store_changed(self, mtype: int) -> None:
        assert self.modes.mission is not None  # set in the constructor
        self.modes.mission.on_store_changed(mtype)
        if mtype == mavlink.MAV_MISSION_TYPE_FENCE:
            self.fence.load()

    def _rtl_destination(self) -> tuple[float, float]:
        """Home or the closest rally point, if closer (PX4 RTL_TYPE 0 "closest safe point";
        ArduPilot AP_Rally::calc_best_rally_or_home_location with RALLY_INCL_HOME 1)."""
        p = self.vehicle.pos
        best = self.vehicle.home_ned[:2]
        assert self.modes.mission is not None  # set in the constructor
        for it in self.mission.stores[mavlink.MAV_MISSION_TYPE_RALLY]:
            ne = self.modes.mission.item_ne(it)
            if math.hypot(ne[0] - p[0], ne[1] - p[1]) < math.hypot(best[0] - p[0], best[1] - p[1]):
                best = ne
        return best

    def _param_pack(self, args: dict[str, int]) -> tuple[bytes | None, int]:
        """ArduPilot's @PARAM/param.pck for ``args`` (start, count, withdefaults)."""
        data = param_pack.pack(
            self.params, args.get("start", 0), args.get("count", 0), bool(args.get("withdefaults"))
        )
        return data, len(self.params)

    def _home_item(self) -> Item:
        """ArduPilot's mission item 0: the home position (absolute altitude)."""
        hn, he, hd = self.vehicle.home_ned
        lat, lon = self.latlon(hn, he)
        alt = self.scenario.home.alt_m - hd
        return Item(
            0, 0, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt
        )

    def handle(self, msg) -> None:
        """Process one decoded MAVLink message (invalid or foreign input changes nothing)."""
        if self.ap_follow is not None:
            self.ap_follow.packet_received(msg)
        self.commands.handle(msg)

    def step(self, dt_s: float | None = None) -> None:
        """Advance by ``dt_s`` sim seconds (default: the scenario's step_s)."""
        dt_us = self.step_us if dt_s is None else int(round(dt_s * 1e6))
        if dt_us <= 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.clock.t_us += dt_us
        dt = dt_us * 1e-6
        self._faults()
        self.mission.tick()
        self.log_transfer.tick()
        self.shell.tick()
        self.commands.calibration.tick()
        self.failures.tick()
        self.modes.timing_rules()
        self.kinematics.step(
            dt, self.modes.velocity_target, self.modes.yaw_rate_command, self.modes.attitude_command
        )
        self.fence.check()
        if self.battery.step(dt) and self.in_air:
            self.modes.set_mode(M.land_mode(self.flavour), "battery_critical")
        self.world.advance_to(self.t_s)
        self.wind.step(dt)
        x, y = self.plume_xy()
        self.truth.update(self.t_s, dt, self.pos[0], self.pos[1], -self.pos[2], x, y, self.in_air)
        if self.t_us >= self._truth_next_us:
            self._truth_next_us = self.t_us + self._truth_period_us
            if self.truth.sink is not None:
                self.truth.emit(self.state_record())
        if self.t_us >= self.telemetry.next_due_us:
            self.telemetry.tick()

    def _faults(self) -> None:
        f = self.scenario.faults
        up = self.link_up
        if up != self.link_was_up:
            self.out.event("link_drop_end" if up else "link_drop_start")
            self.link_was_up = up
        mt = f.mode_takeover
        if mt is not None and not self.takeover_done and self.t_s >= mt.at_s:
            self.takeover_done = True
            mode = M.GENERIC[self.flavour][mt.mode]
            self.out.event("mode_takeover", mode=mode.label)
            self.modes.set_mode(mode, "takeover")
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"RC override: {mode.label}")


def _air_of(kinematics: object) -> Callable[[], tuple[float, float]] | None:
    """The wind the vehicle model pushed the vehicle with at its latest step (the multicopter
    steps before the estimator within a step), or None for a model the air does not push."""
    air = getattr(kinematics, "air_at_vehicle", None)
    if air is None:
        return None
    return lambda: air.wind_ne
