"""One campaign flight, three ways, on the same world seed:

* the full loop: the real pilot (``MavlinkVehicle`` + ``fly_mission``) talking MAVLink over
  loopback UDP to a SITL subprocess (``sim.sitl.process.SitlProcess``), judged by the SITL's
  ground truth;
* the ideal vehicle: the same mission runner, navigator and detector on an in-process
  vehicle in the SITL's own world model (``sim.sitl.world.World``, seeded as the SITL seeds
  it, so the plume is the same realisation): perfect velocity tracking, the true wind at the
  vehicle, the concentration itself as the reading (no sensor lag or noise);
* the straight-upwind baseline: the ideal vehicle flying upwind at ground speed from the
  first detection on (the navigator's ``upwind`` strategy where it exists).

Each returns the same record: the pilot's declared outcome and the truth's verdict.
"""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from plume_pilot.bundled_sitl import LOCKSTEP_IDLE_S
from plume_pilot.campaign.spec import Flight, scenario_yaml
from plume_pilot.flight import fly_mission
from plume_pilot.metrics import judge, source_estimate_error_m
from plume_pilot.mission import Mission, MissionRunner
from plume_pilot.navigation import Strategy
from plume_pilot.vehicle import VehicleError
from plume_pilot.vehicle.fake import FakeFaults, FakeVehicle
from sim.sitl.process import SitlProcess, read_truth
from sim.sitl.scenario import Scenario
from sim.sitl.truth import Truth
from sim.sitl.world import World

# Sim seconds of truth kept per second for the ideal flights (as the SITL's truth_rate_hz).
_IDEAL_TRUTH_HZ = 4.0
# Extra sim time an orphaned SITL runs before it stops by itself (--duration backstop), s.
_BACKSTOP_MARGIN_S = 120.0

# The SITL child dies with its worker (Linux PR_SET_PDEATHSIG), then runs the SITL's
# command line exactly as SitlProcess's default front end would. A worker stopped while it
# was still starting the child (before Popen returned, so its SIGTERM handler had no process
# to kill; the campaign tests signal just then) dies before the prctl takes effect, which
# never fires for a parent already gone: the child then sees another parent and exits.
_SITL_FRONT_END = (
    "import ctypes, os, signal, sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))\n"
    "except (OSError, AttributeError):\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(1)\n"
    "from sim.sitl.cli import main\n"
    "sys.exit(main(sys.argv[2:]))\n"
)


def resolve_sitl_mode(mode: str) -> str:
    """``auto`` -> ``lockstep`` (the SITL harness always has it, and both pilot backends fly
    it); ``lockstep`` and ``speed`` as they are."""
    return "lockstep" if mode == "auto" else mode


# -- the verdict ------------------------------------------------------------------------------
def verdict(
    summary: dict,
    states: list[dict],
    final: dict | None,
    scenario: Scenario,
    arrival_radius_m: float,
) -> dict:
    """The truth's verdict on one flight (``plume_pilot.metrics.judge``) plus the campaign's
    measures: the arrival class, the final distance to the source (at the end of the search)
    and the pilot's source-estimate error."""
    v = judge(summary, states, final)
    t_end = summary["times_s"]["end"] or 0.0
    during = [s for s in states if s["t_s"] <= t_end + 1e-6]
    end_xy = during[-1]["plume_xy_m"] if during else [math.nan, math.nan]
    reached = bool(v["closest_approach_m"] <= arrival_radius_m)
    declared = v["arrival_declared"]
    arrival = ("correct" if reached else "false") if declared else ("missed" if reached else "none")
    est = source_estimate_ne(summary)  # local NED: converted by source_estimate_error_m
    return {
        "outcome": summary["outcome"],
        "reason": summary["reason"],
        "closest_approach_m": v["closest_approach_m"],
        "crossed": v["crossed_source_line"],
        "crossing_abs_y_m": abs(v["crossing_y_m"]) if v["crossing_y_m"] is not None else math.nan,
        # Keys as flights.csv names them ("1", not judge's "1.0").
        "success": {f"{float(r):g}": ok for r, ok in v["crossing_success"].items()},
        "reached": reached,
        "arrival_declared": declared,
        "arrival": arrival,
        "end_plume_xy_m": [float(end_xy[0]), float(end_xy[1])],
        "final_distance_m": float(math.hypot(end_xy[0], end_xy[1])),
        "estimate_error_m": math.nan if est is None else source_estimate_error_m(est, scenario),
        "search_end_s": t_end,
        "failsafes": sorted(set(summary.get("failsafes", [])) | set(v["autopilot_failsafes"])),
    }


def source_estimate_ne(summary: dict) -> tuple[float, float] | None:
    """The pilot's estimate of the source (north, east) from summary.json, in whichever form
    it has it (``ned_m`` list, or ``north_m``/``east_m``, or ``north``/``east``); None if
    absent."""
    se = summary.get("source_estimate")
    if not isinstance(se, dict):
        return None
    for kn, ke in (("north_m", "east_m"), ("north", "east")):
        if se.get(kn) is not None and se.get(ke) is not None:
            return float(se[kn]), float(se[ke])
    ned = se.get("ned_m")
    if isinstance(ned, (list, tuple)) and len(ned) >= 2 and ned[0] is not None:
        return float(ned[0]), float(ned[1])
    return None


# -- the full loop ----------------------------------------------------------------------------
class _Current:
    """The SITL subprocess this worker is flying against, for the SIGTERM handler."""

    sitl: SitlProcess | None = None


def _on_sigterm(signum: int, frame: object) -> None:
    # The campaign is being stopped: the unfinished flight is discarded (resume re-flies
    # it), so its SITL is killed at once rather than asked, and the worker exits.
    p = _Current.sitl.proc if _Current.sitl is not None else None
    if p is not None and p.poll() is None:
        p.kill()
        p.wait()
    os._exit(128 + signum)


def install_worker_handlers() -> None:
    """In a worker process: SIGTERM kills the running SITL and exits (no orphan)."""
    signal.signal(signal.SIGTERM, _on_sigterm)


def upwind_mission(mission: Mission) -> Mission:
    """``mission`` with the navigator's straight-upwind strategy: its sweep, rules and
    arrival unchanged."""
    nav = dataclasses.replace(mission.strategy.navigator, strategy=Strategy.UPWIND)
    return dataclasses.replace(mission, strategy=dataclasses.replace(mission.strategy, navigator=nav))


def fly_full_loop(
    flight: Flight, out: Path, sitl_mode: str, speed: float, arrival_radius_m: float, *, upwind: bool = False
) -> dict:
    """The real pilot against a SITL subprocess; logs in ``out``. ``upwind``: the
    straight-upwind baseline flown the same way (same world seed, vehicle and sensors)."""
    from plume_pilot.sensors import OdourVehicle, UdpOdourSource
    from plume_pilot.sensors.wind import parse_wind_datagram

    out.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.yaml"
    scen_path.write_text(scenario_yaml(flight.scenario))
    truth = out / "truth.jsonl"
    m = upwind_mission(flight.mission) if upwind else flight.mission
    fs = m.failsafes
    backstop = m.max_mission_time_s + fs.arm_timeout_s + fs.takeoff_timeout_s + fs.land_timeout_s
    kwargs: dict = {
        "speed": speed,
        "autopilot": flight.autopilot,
        "seed": flight.seed,
        "truth": truth,
        "log": out / "sitl.log",
        "duration_s": backstop + _BACKSTOP_MARGIN_S,
        "command": (sys.executable, "-c", _SITL_FRONT_END, str(os.getpid())),
    }
    if sitl_mode == "lockstep":
        kwargs["lockstep"] = True
        # A loaded machine can stall the pilot for more than the SITL's default 1 s; running on
        # without it would make the flight depend on the load instead of the seed.
        kwargs["idle_s"] = LOCKSTEP_IDLE_S
    vehicle, port = _pilot_vehicle(flight.pilot_backend, sitl_mode, out)
    if flight.scenario.sensors.wind_source == "anemometer":
        # As `plume-pilot fly --wind udp:...` against `plume-pilot sitl --anemometer udp:...`:
        # the pilot binds a free loopback port, the SITL sends its anemometer there.
        wind = UdpOdourSource("127.0.0.1", 0, parse=parse_wind_datagram, what="wind", warn=lambda _t: None)
        kwargs["anemometer"] = f"udp:127.0.0.1:{wind.address[1]}"
        vehicle = OdourVehicle(vehicle, None, wind=wind)
    sitl = SitlProcess(scen_path, port, **kwargs)
    t0 = time.monotonic()
    error = None
    _Current.sitl = sitl
    try:
        with sitl:
            try:
                # Nothing on the console; fly_mission writes the event lines (phases, exits,
                # the arrival and why) into out/events.log, as for `plume-pilot fly`.
                res = fly_mission(m, vehicle, out, quiet=True)
                summary = res.summary
            except VehicleError as e:
                error = f"{type(e).__name__}: {e}"
                summary = _no_flight_summary(error, flight.autopilot)
    finally:
        _Current.sitl = None
    wall_s = time.monotonic() - t0
    states, _, final = read_truth(truth)
    lost = list(res.log_errors) if error is None else []
    if final is None and sitl.returncode == 3:  # the SITL could not write its truth whole
        lost.append(f"{truth.name}: incomplete (see {out / 'sitl.log'})")
    if lost:  # a flight without its whole record is not judged: the campaign stops on it
        raise OSError(errno.ENOSPC, "logs not written whole: " + "; ".join(lost), str(out))
    rec = verdict(summary, states, final, flight.scenario, arrival_radius_m)
    stream = summary.get("setpoint_stream", {})
    rec.update(
        {
            "wall_s": wall_s,
            "sim_s": final["t_s"] if final else math.nan,
            "sitl_returncode": sitl.returncode,
            # Steps the SITL ran without the pilot's echo: 0 for a flight that is its seed's alone.
            "lockstep_idle_steps": (final or {}).get("link", {}).get("lockstep_idle", -1),
            "error": error or "",
            "setpoint_mean_hz": stream.get("mean_rate_hz", math.nan),
            "setpoint_min_1s_hz": stream.get("min_rate_1s_hz", math.nan),
            "setpoint_windows_below_10hz": stream.get("windows_below_10hz", -1),
            "setpoint_max_gap_s": stream.get("max_gap_s", math.nan),
        }
    )
    return rec


def _pilot_vehicle(pilot_backend: str, sitl_mode: str, out: Path) -> tuple[Any, int]:
    """The pilot's vehicle on a free loopback port, and the port (the SITL sends there).
    MAVSDK's own log lines go to ``out/mavsdk.log``, none to the campaign's console."""
    if pilot_backend == "mavsdk":
        from plume_pilot.vehicle.mavsdk import MavsdkVehicle

        # MAVSDK binds the port itself: take a free one from the kernel and hand it over.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        url = f"udpin:127.0.0.1:{port}"
        lockstep = sitl_mode == "lockstep"
        return MavsdkVehicle(url, log_path=out / "mavsdk.log", log_echo=None, lockstep=lockstep), port
    from plume_pilot.vehicle.mavlink import MavlinkVehicle

    # A lockstep SITL waits for the pilot; the pilot must then consume vehicle time in order too.
    vehicle = MavlinkVehicle("udpin:127.0.0.1:0", lockstep=sitl_mode == "lockstep")
    port = vehicle.open()
    assert port is not None  # a listening link on port 0 is given one
    return vehicle, port


def _no_flight_summary(reason: str, autopilot: str) -> dict:
    return {
        "outcome": "no_connection",
        "reason": reason,
        "autopilot": autopilot,
        "failsafes": [],
        "times_s": {"end": 0.0},
        "source_estimate": None,
        "setpoint_stream": {},
    }


# -- the ideal vehicle ------------------------------------------------------------------------
class IdealVehicle(FakeVehicle):
    """The in-process vehicle in the SITL's world model: velocity follows the command at once
    (within the scenario's speed limit), the wind it reports is the true wind at it, the
    odour reading the concentration at it. Keeps the ground truth as the SITL does. Its
    positions are in the SITL's local NED (origin ``scenario.local_origin_ned_m``), the world
    and the truth in the scenario's NED, as in the full loop."""

    def __init__(self, scenario: Scenario, seed: int) -> None:
        world_ss, sensor_ss = np.random.SeedSequence(seed).spawn(2)  # as sim.sitl.SitlAutopilot
        self.world = World(scenario, np.random.default_rng(world_ss), np.random.default_rng(sensor_ss))
        self.offset_m = scenario.sensors.odour_height_offset_m
        self.origin_ned_m = scenario.local_origin_ned_m
        start = [float(x) - o for x, o in zip(scenario.vehicle_start_ned_m, self.origin_ned_m, strict=True)]
        v = scenario.vehicle
        dt = scenario.world.dt_s
        super().__init__(
            self._odour,
            self._wind,
            dt_s=dt,
            start_ned_m=(start[0], start[1], start[2]),
            velocity_tau_s=dt,  # a = dt / tau = 1: the commanded velocity at once
            max_speed_m_s=v.max_speed_m_s,
            climb_speed_m_s=v.takeoff_speed_m_s,
            battery_start_pct=scenario.battery.start_pct,
            battery_drain_pct_s=scenario.battery.drain_pct_per_s,
            faults=FakeFaults(not_ready_until_s=v.prearm_delay_s),
        )
        self.truth = Truth(scenario.radii_m, scenario.world.plume.source_height_m)
        self.states: list[dict] = []
        self._truth_next_s = 0.0

    def _odour(self, t_s: float, pos: tuple[float, float, float]) -> float:
        self.world.advance_to(t_s)
        o = self.origin_ned_m
        return self.world.concentration_ned(pos[0] + o[0], pos[1] + o[1], -pos[2] + self.offset_m)

    def _wind(self, t_s: float, pos: tuple[float, float, float]) -> tuple[float, float]:
        return self.world.wind_at_vehicle_ned(t_s)

    def _physics(self) -> None:
        super()._physics()
        n, e, d = (p + o for p, o in zip(self.pos, self.origin_ned_m, strict=True))
        x, y = self.world.frame.to_plume(n, e)
        in_air = self.armed and d < -0.1
        self.truth.update(self.t_s, self.dt_s, n, e, -d, x, y, in_air)
        if self.t_s >= self._truth_next_s - 1e-9:
            self._truth_next_s += 1.0 / _IDEAL_TRUTH_HZ
            self.states.append({"t_s": self.t_s, "plume_xy_m": [x, y], "ned_m": [n, e, d]})


def fly_ideal(flight: Flight, arrival_radius_m: float, *, upwind: bool = False) -> dict:
    """The flight's mission on the ideal vehicle in the flight's world (``upwind``: the
    straight-upwind baseline instead of the mission's strategy)."""
    mission: Mission = flight.mission
    if mission.sensor.compensates:  # its reading is the concentration itself: nothing to undo
        mission = dataclasses.replace(mission, sensor=mission.sensor.without_dynamics())
    if upwind:
        nav = dataclasses.replace(mission.strategy.navigator, strategy=Strategy.UPWIND)
        mission = dataclasses.replace(mission, strategy=dataclasses.replace(mission.strategy, navigator=nav))
    vehicle = IdealVehicle(flight.scenario, flight.seed)
    t0 = time.monotonic()
    runner = MissionRunner(mission, vehicle, on_event=lambda t_s, text: None)
    vehicle.connect()
    result = runner.run()
    # The pilot's estimate, as the full loop's summary.json has it (the arrival rule's).
    est = runner.source_estimate
    summary = {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "failsafes": list(result.failsafes),
        "times_s": {"end": result.t_end_s},
        "source_estimate": None if est is None else est.as_dict(),
    }
    rec = verdict(
        summary, vehicle.states, vehicle.truth.final(vehicle.t_s), flight.scenario, arrival_radius_m
    )
    rec["wall_s"] = time.monotonic() - t0
    rec["how"] = "navigator strategy" if upwind else "mission"
    return rec
