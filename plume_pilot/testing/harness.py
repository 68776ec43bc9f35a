"""A lockstep SITL for one scenario, and a flight against it judged by the SITL's truth.

No pytest here (:mod:`plume_pilot.testing.plugin` wraps it in fixtures), so a script or a
notebook can use it too::

    with start_sitl("missions/sitl/demo.yaml", seed=3, workdir=Path("run")) as sitl:
        report = fly_against_sitl("missions/demo.yaml", sitl)
    print(report.outcome, report.final["closest_approach_m"])

The SITL runs in lockstep with the pilot: a flight is as fast as both processes allow and,
for one seed, the same flight every run.
"""

from __future__ import annotations

import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from plume_common import resources
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.flight import fly_mission
from plume_pilot.mission import Mission, MissionResult, MissionRunner, load_mission
from plume_pilot.threshold import mission_in_world, world_threshold
from plume_pilot.vehicle import Vehicle
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.process import SitlProcess, read_truth


@dataclass(frozen=True)
class SitlTruth:
    """The SITL's ground truth so far: state samples, events, and the final record (None
    until the SITL has stopped)."""

    states: list[dict]
    events: list[dict]
    final: dict | None


class SitlHandle:
    """A lockstep SITL process for ``scenario`` listening on a free loopback UDP port.

    ``url`` is the connection string a pilot uses (``udpout:127.0.0.1:PORT``; MAVSDK:
    ``udpout://127.0.0.1:PORT``); the SITL's clock starts when the pilot's first frame
    arrives, so a slow client misses nothing. ``truth()`` reads the ground truth; ``stop()``
    (also on leaving a ``with`` block) ends the process, which then writes its final record.
    Files (truth, SITL log) go to ``workdir``; ``duration_s`` (sim seconds) ends a flight
    that would otherwise never end; ``anemometer`` (``udp:HOST:PORT``) serves the onboard
    anemometer there (``plume-pilot sitl --anemometer``).
    """

    def __init__(
        self,
        scenario: str | Path | None = None,
        *,
        autopilot: str = "px4",
        seed: int = 0,
        workdir: str | Path | None = None,
        lead_ms: int | None = None,
        duration_s: float | None = None,
        ready_timeout_s: float = 30.0,
        anemometer: str | None = None,
    ) -> None:
        self.scenario_path = Path(scenario) if scenario is not None else resources.demo_scenario()
        self.scenario_path = resources.resolve(self.scenario_path)
        self.autopilot, self.seed = autopilot, int(seed)
        self.workdir = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="plume-sitl-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.truth_path = self.workdir / "truth.jsonl"
        self.log_path = self.workdir / "sitl.log"
        self.process = SitlProcess(
            self.scenario_path,
            url="udpin:127.0.0.1:0",
            lockstep=True,
            lead_ms=lead_ms,
            port_file=self.workdir / "sitl.port",
            autopilot=autopilot,
            seed=self.seed,
            truth=self.truth_path,
            log=self.log_path,
            duration_s=duration_s,
            anemometer=anemometer,
        )
        self.process.__enter__()
        try:
            self.port = self.process.wait_port(ready_timeout_s)
        except BaseException:
            self.process.stop()
            raise
        self.url = f"udpout:127.0.0.1:{self.port}"

    def threshold(self) -> float:
        """The detection threshold of the scenario's world (for missions that leave it)."""
        return world_threshold(load_scenario(self.scenario_path).world)

    def vehicle(self, **kwargs) -> MavlinkVehicle:
        """A lockstep pilot backend for this SITL (not yet connected)."""
        return MavlinkVehicle(self.url, lockstep=True, **kwargs)

    def truth(self) -> SitlTruth:
        states, events, final = read_truth(self.truth_path)
        return SitlTruth(states, events, final)

    @property
    def returncode(self) -> int | None:
        return self.process.returncode

    def stop(self) -> int | None:
        """Stop the SITL (SIGINT: it writes its final truth record); idempotent."""
        return self.process.stop()

    def __enter__(self) -> SitlHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_sitl(scenario: str | Path | None = None, **kwargs) -> SitlHandle:
    """Start a lockstep SITL (see :class:`SitlHandle` for the arguments)."""
    return SitlHandle(scenario, **kwargs)


@dataclass(frozen=True)
class FlightReport:
    """A flight against the SITL: the pilot's result and the simulator's truth.

    ``result`` is the runner's :class:`MissionResult` (``result.outcome``, ``.reason``);
    ``summary`` the flight summary (``summary.json``) when flown by the stock runner;
    ``final`` the SITL's final truth record (``closest_approach_m``, ``success`` by radius,
    ``failsafes``, link counters)."""

    result: MissionResult
    truth_states: list[dict]
    truth_events: list[dict]
    final: dict | None
    summary: dict | None = None
    log_dir: Path | None = None

    @property
    def outcome(self) -> str:
        return self.result.outcome.value

    @property
    def closest_approach_m(self) -> float | None:
        return None if self.final is None else self.final.get("closest_approach_m")


RunnerFactory = Callable[[Mission, Vehicle], MissionRunner]


def fly_against_sitl(
    mission: Mission | str | Path,
    sitl: SitlHandle,
    *,
    runner: RunnerFactory | None = None,
    log_dir: str | Path | None = None,
    connect_timeout_s: float = 30.0,
    quiet: bool = True,
    stop_event: threading.Event | None = None,
) -> FlightReport:
    """Fly ``mission`` (a :class:`Mission` or a mission file) against ``sitl`` in lockstep,
    then stop the SITL and return the :class:`FlightReport`.

    A mission that leaves ``sensor.threshold`` unset gets the scenario world's. ``runner``
    (optional) builds the runner from the mission and the connected vehicle, e.g. a
    :class:`MissionRunner` subclass with a scripted search; by default the stock runner
    flies it through :func:`plume_pilot.flight.fly_mission`, with its logs
    (``trajectory.csv``, ``summary.json``) in ``log_dir`` (default: the SITL's workdir);
    ``stop_event`` is its in-process Ctrl-C."""
    m = mission if isinstance(mission, Mission) else load_mission(resources.resolve(mission))
    m = mission_in_world(m, load_scenario(sitl.scenario_path).world)
    out = Path(log_dir) if log_dir is not None else sitl.workdir / "flight"
    out.mkdir(parents=True, exist_ok=True)
    vehicle = sitl.vehicle(tlog=out / "flight.tlog")
    summary = None
    try:
        if runner is None:
            res = fly_mission(
                m, vehicle, out, quiet=quiet, connect_timeout_s=connect_timeout_s, stop_event=stop_event
            )
            result, summary = res.outcome, res.summary
        else:
            try:
                vehicle.connect(timeout_s=connect_timeout_s)
                result = runner(m, vehicle).run()
            finally:
                vehicle.close()
    finally:
        sitl.stop()
    truth = sitl.truth()
    return FlightReport(result, truth.states, truth.events, truth.final, summary, out)
