"""What a campaign is: the file schema, its grid, and the flights it expands to.

A campaign file (``missions/campaign/*.yaml``) names a mission and a SITL scenario (paths
relative to the file, or bundled ones) and a grid of named factors; flight ``i`` of ``N``
flies grid cell ``i mod cells`` (cells in file order, the first key slowest) on world seed
``seed + i``, so any ``N`` covers the grid evenly and the flights of two campaigns with the
same seed share their worlds cell for cell.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plume_common import dataconf, resources
from plume_common.dataconf import ConfigError, check_int, check_positive
from plume_common.sensor_presets import ODOUR_PRESETS
from plume_pilot.bundled_sitl import belief_reach_error, load_scenario
from plume_pilot.detector import DetectorParams
from plume_pilot.mission import Mission, load_mission
from plume_pilot.navigation import CastVariant, Strategy
from plume_pilot.running.files import config_hash, jsonable
from plume_pilot.threshold import mission_in_world
from sim.sitl.scenario import VEHICLE_MODELS, WIND_SOURCES, Scenario
from sim.sitl.world import PlumeFrame

SITL_MODES = ("auto", "lockstep", "speed")
FLAVOURS = ("px4", "ardupilot")
# The pilot's vehicle backends, as `plume-pilot fly --backend` names them.
PILOT_BACKENDS = ("pymavlink", "mavsdk")
# Fastest free-running SITL speed-up the MAVSDK backend is flown at (lockstep has no limit): at
# 4x its setpoint stream held 17-20 Hz of vehicle time in every 1 s window (demo world, both
# flavours); at 10x PX4 refused offboard.
MAVSDK_MAX_SPEED = 4.0


@dataclass(frozen=True)
class SitlOptions:
    """How the SITL subprocesses run: ``lockstep`` (sim time waits for the pilot), ``speed``
    (``speed`` x wall time), or ``auto`` (lockstep where the SITL harness supports it)."""

    mode: str = "auto"
    speed: float = 10.0

    def __post_init__(self) -> None:
        if self.mode not in SITL_MODES:
            raise ValueError(f"mode: must be one of {list(SITL_MODES)}, got {self.mode!r}")
        check_positive("speed", self.speed)


@dataclass(frozen=True)
class CampaignSpec:
    """One campaign file. ``grid``: factor name -> list of values (see :data:`GRID_KEYS`)."""

    name: str = "campaign"
    description: str = ""
    mission: str = "demo.yaml"
    scenario: str = "sitl/demo.yaml"
    grid: dict[str, Any] = field(default_factory=dict)
    flights: int = 20
    seed: int = 0
    # Caps the mission's own limit (short test campaigns); None keeps the mission's.
    max_mission_time_s: float | None = None
    # "Arrived" is judged against this distance of closest approach (truth).
    arrival_radius_m: float = 2.0
    sitl: SitlOptions = field(default_factory=SitlOptions)
    # Also fly each world with the ideal vehicle and the straight-upwind baseline.
    ideal: bool = True
    # Also fly the straight-upwind baseline through the full loop (the SITL's vehicle, wind
    # estimate and sensor, the mission's sweep and rules): the baseline that differs from the
    # full loop in the strategy alone.
    sitl_baseline: bool = False
    # The mission is told the odour sensor's dynamics, so the detector compensates them, as
    # a user who knows their sensor configures it: its sensor.lag_s is the scenario's
    # sensors.odour_lag_s (a symmetric sensor), or its sensor.rise_s/decay_s the scenario's
    # rise and decay time constants (a preset or odour_rise_s/odour_decay_s). The ideal
    # vehicle reads the concentration itself, so its detector never compensates.
    mission_knows_sensor_lag: bool = False
    # The pilot's vehicle backend for the full-loop flights (the ideal flights are in-process).
    # Both fly lockstep (MAVSDK through its raw link's gate) and free-running.
    pilot_backend: str = "pymavlink"

    def __post_init__(self) -> None:
        if self.pilot_backend not in PILOT_BACKENDS:
            raise ValueError(
                f"pilot_backend: must be one of {list(PILOT_BACKENDS)}, got {self.pilot_backend!r}"
            )
        check_int("flights", self.flights, 1)
        check_int("seed", self.seed, 0)
        check_positive("arrival_radius_m", self.arrival_radius_m)
        if self.max_mission_time_s is not None:
            check_positive("max_mission_time_s", self.max_mission_time_s)
        if not self.name or not all(c.isalnum() or c in "-_." for c in self.name):
            raise ValueError(f"name: must be a non-empty word (letters, digits, - _ .), got {self.name!r}")


def pilot_backend_refusal(pilot_backend: str, sitl_mode: str, speed: float) -> str | None:
    """Why the full-loop flights cannot be flown so (``sitl_mode`` and ``speed`` as flown,
    the file's or the command line's), or None."""
    if pilot_backend != "mavsdk" or sitl_mode == "lockstep":
        return None
    if speed > MAVSDK_MAX_SPEED:
        return (
            f"speed {speed:g}: at most {MAVSDK_MAX_SPEED:g} with the MAVSDK backend free-running "
            "(or fly it in lockstep)"
        )
    return None


def _wind(sc: Scenario, **kw: Any) -> Scenario:
    w = dataclasses.replace(sc.world.wind, **kw)
    return dataclasses.replace(sc, world=dataclasses.replace(sc.world, wind=w))


def _sensors(sc: Scenario, **kw: Any) -> Scenario:  # a key of SensorParams each
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, **kw))


def _odour_sensor(sc: Scenario, preset: str) -> Scenario:
    """The sensor is the preset: its rise, decay and noise (the scenario's own odour time
    constants and noise are cleared, or they would override it)."""
    return _sensors(
        sc, odour_preset=preset, odour_lag_s=None, odour_rise_s=None, odour_decay_s=None, odour_noise=None
    )


def _source_height(sc: Scenario, h: Any) -> Scenario:
    """The source at ``h`` m above ground (its NED down follows); ``ground`` is 0 m with the
    ground reflecting (``world.plume.ground_reflection``). ``flight`` is resolved to the
    mission's search altitude before this (:meth:`Campaign.flight`)."""
    ground = h == "ground"
    height = 0.0 if ground else float(h)
    plume = dataclasses.replace(sc.world.plume, source_height_m=height)
    if ground:
        plume = dataclasses.replace(plume, ground_reflection=True)
    # NED down of a 3-element source follows the height (0.0, not -0.0, on the ground).
    src = list(sc.source_ned_m[:2]) + ([-height if height else 0.0] if len(sc.source_ned_m) == 3 else [])
    return dataclasses.replace(sc, world=dataclasses.replace(sc.world, plume=plume), source_ned_m=src)


def _start_distance(sc: Scenario, d: float) -> Scenario:
    """The start moved along the plume's axis to ``d`` m downwind, its crosswind offset kept."""
    frame = PlumeFrame(sc.wind_from_deg, tuple(sc.source_ned_m[:2]))
    _, y0 = frame.to_plume(sc.vehicle_start_ned_m[0], sc.vehicle_start_ned_m[1])
    n, e = frame.to_ned(d, y0)
    return dataclasses.replace(sc, vehicle_start_ned_m=[n, e, 0.0])


def _start_crosswind(sc: Scenario, y: float) -> Scenario:
    """The start moved across the plume's axis to ``y`` m (plume frame, left of downwind
    positive), its distance downwind kept."""
    frame = PlumeFrame(sc.wind_from_deg, tuple(sc.source_ned_m[:2]))
    x0, _ = frame.to_plume(sc.vehicle_start_ned_m[0], sc.vehicle_start_ned_m[1])
    n, e = frame.to_ned(x0, y)
    return dataclasses.replace(sc, vehicle_start_ned_m=[n, e, 0.0])


def _cast(m: Mission, v: str) -> Mission:
    nav = dataclasses.replace(m.strategy.navigator, cast=CastVariant(v))
    return dataclasses.replace(m, strategy=dataclasses.replace(m.strategy, navigator=nav))


def _strategy(m: Mission, v: str) -> Mission:
    """The mission flown with navigator strategy ``v``; the entropy arrival rule is dropped
    for a strategy without a belief (it has nothing to read)."""
    nav = dataclasses.replace(m.strategy.navigator, strategy=Strategy(v))
    arrival = m.arrival
    if nav.strategy is not Strategy.INFOTAXIS:
        arrival = dataclasses.replace(arrival, max_entropy_bits=None)
    return dataclasses.replace(m, strategy=dataclasses.replace(m.strategy, navigator=nav), arrival=arrival)


# Grid factor -> (what it sets, how it applies to a scenario; None: not a scenario change).
GRID_KEYS: dict[str, tuple[str, Any]] = {
    "turbulence_intensity": (
        "world.wind.turbulence_intensity",
        lambda s, v: _wind(s, turbulence_intensity=v),
    ),
    "meander_amplitude_m_s": (
        "world.wind.meander_amplitude_m_s",
        lambda s, v: _wind(s, meander_amplitude_m_s=v),
    ),
    "autopilot": ("the SITL's flavour, px4 or ardupilot", None),
    "start_distance_m": ("start distance downwind of the source, m", _start_distance),
    "odour_lag_s": ("sensors.odour_lag_s", lambda s, v: _sensors(s, odour_lag_s=v)),
    "odour_noise": ("sensors.odour_noise", lambda s, v: _sensors(s, odour_noise=v)),
    "odour_rate_hz": ("sensors.odour_rate_hz", lambda s, v: _sensors(s, odour_rate_hz=v)),
    # Vehicle dynamics: the SITL's vehicle model (sim.sitl.scenario.VEHICLE_MODELS).
    "vehicle_model": (
        "vehicle.model, multicopter or ideal_lag",
        lambda s, v: dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, model=v)),
    ),
    # The odour sensor's preset and the source's height (a real gas sensor, a source on the ground).
    "odour_sensor": (f"sensors.odour_preset, one of {list(ODOUR_PRESETS)}", _odour_sensor),
    "source_height": (
        "world.plume.source_height_m: ground (0 m, reflecting ground), flight (the mission's "
        "search altitude) or metres",
        _source_height,
    ),
    # Wind as the vehicle knows it: what the pilot's wind comes from (an anemometer flight
    # serves the SITL's anemometer port and reads it, flights.fly_full_loop).
    "wind_source": (
        "sensors.wind_source: truth_lowpass, estimate (the autopilot's) or anemometer",
        lambda s, v: _sensors(s, wind_source=v),
    ),
    # Field starts and the navigator's cast: the start's crosswind offset, and the cast
    # variant the mission's navigator flies (a mission change, not a world one).
    "start_crosswind_m": ("start crosswind offset, plume frame, m (left of downwind +)", _start_crosswind),
    "cast": ("strategy.navigator.cast: paper, centred or expanding", None),
    # The navigator's strategy (the mission's other keys, infotaxis's grid included, kept).
    "strategy": ("strategy.navigator.strategy: crossing_time, internal_counter, upwind or infotaxis", None),
}
# Factors that change the mission rather than the world: name -> how.
MISSION_KEYS: dict[str, Any] = {"cast": _cast, "strategy": _strategy}
# Factors whose values are words, each with its allowed values.
_WORDS: dict[str, tuple[str, ...]] = {
    "autopilot": FLAVOURS,
    "cast": tuple(c.value for c in CastVariant),
    "strategy": tuple(s.value for s in Strategy),
    "vehicle_model": VEHICLE_MODELS,
    "odour_sensor": tuple(ODOUR_PRESETS),
    "wind_source": WIND_SOURCES,
}
# source_height takes a word (ground, flight) or a number of metres.
_NUMERIC = {k for k in GRID_KEYS if k not in _WORDS and k != "source_height"}


@dataclass(frozen=True)
class Flight:
    """One flight of a campaign: its index, world seed, grid cell and what it flies."""

    index: int
    seed: int
    cell: dict[str, Any]
    autopilot: str
    scenario: Scenario
    mission: Mission
    pilot_backend: str = "pymavlink"


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign: the spec, the files it names, its cells and its flights."""

    spec: CampaignSpec
    source: str
    mission_path: Path
    scenario_path: Path
    mission: Mission
    scenario: Scenario
    cells: list[dict[str, Any]]
    n_flights: int
    seed: int

    def flight(self, i: int) -> Flight:
        cell = self.cells[i % len(self.cells)]
        sc = self.scenario
        for k, v in cell.items():
            apply = GRID_KEYS[k][1]
            if apply is not None:
                sc = apply(sc, _resolve(k, v, self.mission))
        mission = self.mission
        for k, v in cell.items():
            if k in MISSION_KEYS:
                mission = MISSION_KEYS[k](mission, v)
        mission = mission_in_world(mission, sc.world)
        if self.spec.mission_knows_sensor_lag:
            mission = dataclasses.replace(mission, sensor=told_sensor(mission.sensor, sc))
        autopilot = str(cell.get("autopilot", "px4"))
        return Flight(i, self.seed + i, dict(cell), autopilot, sc, mission, self.spec.pilot_backend)

    def flights(self) -> list[Flight]:
        return [self.flight(i) for i in range(self.n_flights)]

    @property
    def grid_keys(self) -> list[str]:
        return list(self.spec.grid)

    def config(self) -> dict:
        """Everything the results depend on, JSON-ready (resume refuses a different one)."""
        spec = dataclasses.asdict(self.spec)
        if spec["pilot_backend"] == "pymavlink":  # as before the key existed: old runs resume
            del spec["pilot_backend"]
        return {
            "campaign": spec,
            "mission": jsonable(dataclasses.asdict(self.mission)),
            "scenario": jsonable(dataclasses.asdict(self.scenario)),
            "cells": self.cells,
            "flights": self.n_flights,
            "seed": self.seed,
        }

    def config_hash(self, sitl_mode: str) -> str:
        return config_hash({**self.config(), "sitl_mode": sitl_mode})


def _resolve(k: str, v: Any, mission: Mission) -> Any:
    """A grid value as its scenario change needs it (``flight``: the mission's altitude)."""
    if k == "source_height" and v == "flight":
        return float(mission.search_altitude_m)
    return v


def told_sensor(sensor: DetectorParams, sc: Scenario) -> DetectorParams:
    """``sensor`` told the dynamics of the scenario's odour sensor: ``lag_s`` for a symmetric
    sensor given by ``odour_lag_s`` (or none), else its rise and decay time constants."""
    sens = sc.sensors
    bare = sensor.without_dynamics()
    if sens.odour_preset == "ideal" and sens.odour_rise_s is None and sens.odour_decay_s is None:
        lag = 0.0 if sens.odour_lag_s is None else float(sens.odour_lag_s)
        return dataclasses.replace(bare, lag_s=lag)
    rise_s, decay_s = sens.odour_time_constants()
    return dataclasses.replace(bare, rise_s=rise_s, decay_s=decay_s)


def _find(name: str, base: Path, key: str, source: str) -> Path:
    p = base / name
    if p.exists():
        return p
    r = resources.resolve(name)
    if not r.exists():
        raise ConfigError(f"no such file {name!r} (beside the campaign file or bundled)", key, source)
    return r


def _check_value(k: str, v: Any, source: str, i: int, base: Scenario, mission: Mission) -> None:
    key = f"grid.{k}[{i}]"
    if k in _WORDS:
        if v not in _WORDS[k]:
            raise ConfigError(f"must be one of {list(_WORDS[k])}, got {v!r}", key, source)
        apply = GRID_KEYS[k][1]
        if apply is not None:
            try:
                apply(base, v)
            except (ValueError, TypeError) as e:
                raise ConfigError(getattr(e, "reason", None) or str(e), key, source) from None
        return
    if k == "source_height":
        if v not in ("ground", "flight") and (
            isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0
        ):
            raise ConfigError(
                f"must be ground, flight or a height >= 0 m (not below ground), got {v!r}", key, source
            )
        try:
            GRID_KEYS[k][1](base, _resolve(k, v, mission))
        except (ValueError, TypeError) as e:
            raise ConfigError(getattr(e, "reason", None) or str(e), key, source) from None
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"must be a finite number, got {v!r}", key, source)
    if k == "start_distance_m" and v <= 0:
        raise ConfigError(f"must be > 0 (downwind of the source), got {v}", key, source)
    try:
        GRID_KEYS[k][1](base, float(v))
    except (ValueError, TypeError) as e:  # the scenario's own validation (ParameterError)
        raise ConfigError(getattr(e, "reason", None) or str(e), key, source) from None


def load_campaign(
    path: str | Path, *, flights: int | None = None, seed: int | None = None, pilot_backend: str | None = None
) -> Campaign:
    """Load and validate a campaign file (and the mission and scenario it names); errors are
    :class:`ConfigError` naming the file and the key. ``flights``/``seed``/``pilot_backend``
    override the file's."""
    p = Path(path)
    source = str(p)
    spec = dataconf.load(CampaignSpec, p)
    if pilot_backend is not None:
        try:
            spec = dataclasses.replace(spec, pilot_backend=pilot_backend)
        except ValueError as e:
            raise ConfigError(str(e).split(": ", 1)[-1], "--pilot-backend") from None
    if flights is not None and (isinstance(flights, bool) or flights < 1):
        raise ConfigError(f"must be >= 1, got {flights}", "--flights")
    if seed is not None and seed < 0:
        raise ConfigError(f"must be >= 0, got {seed}", "--seed")
    base_dir = p.parent
    mission_path = _find(spec.mission, base_dir, "mission", source)
    scenario_path = _find(spec.scenario, base_dir, "scenario", source)
    mission = load_mission(mission_path)
    if spec.max_mission_time_s is not None:
        mission = dataclasses.replace(
            mission, max_mission_time_s=min(mission.max_mission_time_s, spec.max_mission_time_s)
        )
    scenario = load_scenario(scenario_path)
    keys, values = [], []
    for k, v in spec.grid.items():
        if k not in GRID_KEYS:
            raise ConfigError(f"unknown grid factor (allowed: {', '.join(GRID_KEYS)})", f"grid.{k}", source)
        if not isinstance(v, list) or not v:
            raise ConfigError("must be a non-empty list of values", f"grid.{k}", source)
        for i, x in enumerate(v):
            _check_value(k, x, source, i, scenario, mission)
        keys.append(k)
        values.append([float(x) if k in _NUMERIC else x for x in v])
    cells: list[dict] = [{}]
    for k, v in zip(keys, values, strict=True):
        cells = [{**c, k: x} for c in cells for x in v]
    campaign = Campaign(
        spec=spec,
        source=source,
        mission_path=mission_path,
        scenario_path=scenario_path,
        mission=mission,
        scenario=scenario,
        cells=cells,
        n_flights=spec.flights if flights is None else int(flights),
        seed=spec.seed if seed is None else int(seed),
    )
    _check_belief_reach(campaign, mission_path)
    return campaign


def _check_belief_reach(c: Campaign, mission_path: Path) -> None:
    """Every cell that flies infotaxis has a belief grid that holds its world's source."""
    for i, cell in enumerate(c.cells):
        f = c.flight(i)
        err = belief_reach_error(f.mission, f.scenario)
        if err is not None:
            raise ConfigError(f"{err[1]} (grid cell {cell} of {c.source})", err[0], str(mission_path))


def scenario_yaml(sc: Scenario) -> str:
    """A scenario as YAML the SITL's strict loader reads back to the same scenario."""
    import yaml

    return yaml.safe_dump(jsonable(dataclasses.asdict(sc)), sort_keys=False)


__all__ = [
    "FLAVOURS",
    "GRID_KEYS",
    "MAVSDK_MAX_SPEED",
    "PILOT_BACKENDS",
    "SITL_MODES",
    "Campaign",
    "CampaignSpec",
    "Flight",
    "SitlOptions",
    "load_campaign",
    "pilot_backend_refusal",
    "scenario_yaml",
]
