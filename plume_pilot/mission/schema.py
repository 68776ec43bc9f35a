"""The mission file: frozen dataclasses, validated on construction, loaded strictly from
YAML by :mod:`plume_common.dataconf` (unknown keys and bad values name file, key, reason)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

from plume_common import dataconf
from plume_common.dataconf import ConfigError, check_finite, check_int, check_positive, check_range
from plume_pilot.detector import DetectorParams
from plume_pilot.navigation import NavigatorParams, Strategy


class Action(enum.Enum):
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"


class LostAction(enum.Enum):
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    WIDE_CAST = "wide_cast"
    SWEEP = "sweep"  # the mission's plume-finding sweep again, from where the plume was lost


class RestoreAction(enum.Enum):
    RESUME = "resume"  # re-enter offboard and carry on searching
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    EXIT = "exit"  # send nothing more; the autopilot's own failsafe stays in charge


@dataclass(frozen=True)
class Transit:
    """Fly to this local-NED point (north, east, m) before searching."""

    north_m: float
    east_m: float
    speed_m_s: float = 1.0
    tolerance_m: float = 0.5

    def __post_init__(self) -> None:
        check_finite("north_m", self.north_m)
        check_finite("east_m", self.east_m)
        check_positive("speed_m_s", self.speed_m_s)
        check_positive("tolerance_m", self.tolerance_m)


@dataclass(frozen=True)
class StrategyConfig:
    """The navigator (its parameters are :class:`NavigatorParams`, defaults included) and the
    rate it is stepped at."""

    navigator: NavigatorParams = field(default_factory=NavigatorParams)
    # Navigator step rate, Hz of vehicle time (detections are sampled at this rate).
    step_hz: float = 10.0
    seed: int = 0
    # Surge line hold: while the navigator flies upwind (in a puff, surging), the part of
    # the vehicle's offset from the line through the newest detection (along the command)
    # that lies across it is flown back at this gain (1/s), at most line_hold_max_m_s. A
    # real autopilot's velocity lag carries the vehicle on across a thin plume after the
    # crossing a cast ended with; 0 flies the navigator's command as it is.
    line_hold_gain_per_s: float = 0.0
    line_hold_max_m_s: float = 0.5

    def __post_init__(self) -> None:
        check_positive("line_hold_gain_per_s", self.line_hold_gain_per_s, allow_zero=True)
        check_positive("line_hold_max_m_s", self.line_hold_max_m_s)
        check_positive("step_hz", self.step_hz)
        check_range("step_hz", self.step_hz, 0.0, 50.0)
        check_int("seed", self.seed, 0)


@dataclass(frozen=True)
class Arrival:
    """How arrival at the source is declared from the odour alone (the pilot cannot know
    where the source is), and where the source is estimated to be.

    Upwind of a point source there is no odour, so a vehicle that leaves the plume upwind
    has passed the source. *Leash*: once the vehicle is ``max_upwind_of_last_detection_m``
    upwind (along the mean wind) of the newest detection, the upwind part of its command is
    cut and it returns ``return_m`` downwind of the detections' upwind edge, on the edge's
    crosswind line, at ``return_speed_m_s``; if no odour is met there it zigzags crosswind
    for ``seek_s``, then hands back to the navigator (each return in a row that met nothing
    goes ``return_m`` further downwind). Once a reading >= ``odour_level`` was seen, no
    detection for ``lost_s`` (the navigator's casts are short near the source) also returns
    downwind. An odour met while returning is a *re-entry*. An upwind exit whose plume
    contact (since the re-entry) reached no further upwind than ``confirm_m`` beyond the
    edge confirms the edge; one that reached further (upwind or lost exit) moves it. A lost
    exit counts as an upwind one once the vehicle had flown ``upwind_exit_m`` upwind of the
    newest detection (None: never).
    After ``min_reentries`` confirmations in a row, and once a reading >= ``odour_level``
    (young, concentrated puffs, i.e. near the source) was seen, arrival is declared: the
    estimate is the upwind edge moved ``edge_offset_m`` further upwind (the last puffs are
    met downwind of the source), the vehicle flies there (``goto_speed_m_s``, within
    ``goto_tolerance_m``, at most ``goto_timeout_s``) and the end action is performed
    there. "Upwind" is along the measured wind averaged over ``wind_average_s``."""

    odour_level: float = 2.0
    max_upwind_of_last_detection_m: float = 2.5
    return_m: float = 2.0
    return_speed_m_s: float = 0.5
    seek_s: float = 20.0
    lost_s: float = 10.0
    min_reentries: int = 2
    confirm_m: float = 1.0
    edge_offset_m: float = 0.0
    min_uncertainty_m: float = 0.3
    wind_average_s: float = 30.0
    goto_speed_m_s: float = 0.5
    goto_tolerance_m: float = 0.3
    goto_timeout_s: float = 60.0
    # A "lost" exit (no odour for lost_s) counts as leaving the plume upwind once the
    # vehicle has flown this far upwind of the newest detection meanwhile (None: only the
    # leash's exits do). A long leash is rarely reached by the navigator's slow casts.
    upwind_exit_m: float | None = None
    # Once arrival is declared, fly this far straight upwind of the estimate (at most
    # max_upwind_of_last_detection_m upwind of the edge) before flying back to it: odour met
    # on the pass moves the edge and so the estimate (None: straight to the estimate).
    confirm_pass_m: float | None = None
    # The confirming pass zigzags this far either side of the line (None: straight). And
    # odour met on it more than withdraw_m upwind of the edge it was declared on withdraws
    # the declaration: the navigator tracks on from there (None: the pass only moves the
    # estimate). A plume left through its side looks like one left upwind.
    confirm_pass_width_m: float | None = None
    withdraw_m: float | None = None
    # The rules that read clean air as the plume's upwind end (the leash, the upwind exit,
    # no odour for lost_s) engage only once a reading >= near_level was seen (None: from
    # the first detection). Far downwind the plume is patchy and meanders: its gaps of
    # clean air are not its end, and readings there are weak (a puff's peak falls as its
    # size grows), so a strong one is evidence of being near the source.
    near_level: float | None = None
    # With near_level: the rules stay engaged this long after the newest reading >=
    # near_level (None: for good). A meandering plume carries strong puffs metres
    # downwind of the source now and then; weak readings since say it is not near.
    near_hold_s: float | None = None
    # Before they engage: the command's upwind component is cut once the vehicle is this
    # far upwind of the newest detection (None: not cut). No exit is counted and nothing
    # pulls the vehicle back: a cast without odour stops drifting upwind, past a source
    # whose readings were too weak to engage the rules.
    far_leash_m: float | None = None
    # An upwind exit confirms the edge only if its episode (the contact since the re-entry)
    # had a reading >= confirm_level; a weaker one starts the count again (None: any).
    # A gap in a meandering plume is re-entered among weak, old puffs; the source's end
    # among young, strong ones.
    confirm_level: float | None = None
    # Infotaxis only (refused with another strategy): arrival is also declared once the
    # belief's entropy is at most this many bits, and the vehicle flies to the belief's
    # maximum (None: off; plume_pilot.mission.belief).
    max_entropy_bits: float | None = None
    # From the first detection on, the search (tracking, returns, re-entries, the pass and
    # the flight to the estimate) flies at this altitude, m, instead of search_altitude_m;
    # the sweep before it stays there (None: never descend). For a source known to be on
    # the ground: the odour at height h ends some 1.5-2.5 h downwind of it (the plume's
    # upwind edge rises with distance), so the upwind edge read low lies nearer the source.
    descend_to_m: float | None = None
    # Arrival is also declared once, with the near-source rules engaged, the detections'
    # upwind edge has moved no more than dwell_m upwind for dwell_s while readings >=
    # dwell_level (None: confirm_level, else odour_level) keep coming (the newest within
    # lost_s), whatever the exits were (None: off). Near the source the vehicle can
    # circle it for minutes among strong readings with exits that never confirm: lost
    # exits, or confirmations cancelled by the edge creeping upwind by confirm_m.
    dwell_s: float | None = None
    dwell_m: float = 1.0
    dwell_level: float | None = None

    def __post_init__(self) -> None:
        check_positive("odour_level", self.odour_level)
        check_positive("dwell_m", self.dwell_m)
        for n in (
            "near_level",
            "near_hold_s",
            "far_leash_m",
            "confirm_level",
            "max_entropy_bits",
            "descend_to_m",
            "dwell_s",
            "dwell_level",
        ):
            if getattr(self, n) is not None:
                check_positive(n, getattr(self, n))
        if self.upwind_exit_m is not None:
            check_positive("upwind_exit_m", self.upwind_exit_m)
        for n in ("confirm_pass_m", "confirm_pass_width_m", "withdraw_m"):
            if getattr(self, n) is not None:
                check_positive(n, getattr(self, n))
        shaped = self.confirm_pass_width_m is not None or self.withdraw_m is not None
        if self.confirm_pass_m is None and shaped:
            raise ValueError("confirm_pass_width_m / withdraw_m: need confirm_pass_m (they shape the pass)")
        for n in (
            "max_upwind_of_last_detection_m",
            "return_m",
            "return_speed_m_s",
            "seek_s",
            "lost_s",
            "confirm_m",
            "wind_average_s",
            "goto_speed_m_s",
            "goto_tolerance_m",
            "goto_timeout_s",
        ):
            check_positive(n, getattr(self, n))
        check_int("min_reentries", self.min_reentries, 1)
        check_finite("edge_offset_m", self.edge_offset_m)
        check_positive("min_uncertainty_m", self.min_uncertainty_m, allow_zero=True)
        if abs(self.edge_offset_m) > self.max_upwind_of_last_detection_m:
            raise ValueError(
                f"edge_offset_m: must be within +-max_upwind_of_last_detection_m "
                f"({self.max_upwind_of_last_detection_m}), got {self.edge_offset_m}"
            )


@dataclass(frozen=True)
class WideCastConfig:
    """Crosswind zigzag with growing legs to re-acquire a lost plume."""

    leg_s: float = 4.0
    growth: float = 1.5
    speed_m_s: float = 0.5
    max_s: float = 60.0
    # When wide casting finds nothing within max_s.
    then: Action = Action.RTL

    def __post_init__(self) -> None:
        check_positive("leg_s", self.leg_s)
        check_range("growth", self.growth, 1.0, math.inf)
        check_positive("speed_m_s", self.speed_m_s)
        check_positive("max_s", self.max_s)


@dataclass(frozen=True)
class SweepConfig:
    """The plume-finding sweep before the first detection (:mod:`plume_pilot.mission.sweep`):
    legs across the mean wind, ``width_m`` wide in all, each ``leg_upwind_m`` further upwind,
    flown at ``speed_m_s``."""

    width_m: float = 20.0
    leg_upwind_m: float = 2.0
    speed_m_s: float = 1.0

    def __post_init__(self) -> None:
        check_positive("width_m", self.width_m)
        check_positive("leg_upwind_m", self.leg_upwind_m, allow_zero=True)
        check_positive("speed_m_s", self.speed_m_s)


@dataclass(frozen=True)
class SearchConfig:
    """Before the first detection: hover where the search begins (``sweep: null``, the
    paper's flier waits for odour) or sweep for the plume."""

    sweep: SweepConfig | None = None


@dataclass(frozen=True)
class PlumeLost:
    """No detection for ``after_s`` (after the first one) -> ``action`` (``sweep``: the
    mission's ``search.sweep`` again from the newest detection, until a detection).

    The sweep's bounds: it turns back downwind once ``sweep_upwind_limit_m`` upwind of the
    most upwind detection (a point source has no odour upwind of itself, and a detection
    that far from the source was never seen), and back upwind once
    ``sweep_downwind_limit_m`` downwind of the newest detection. None: no bound."""

    after_s: float = 30.0
    action: LostAction = LostAction.WIDE_CAST
    wide_cast: WideCastConfig = field(default_factory=WideCastConfig)
    sweep_upwind_limit_m: float | None = None
    sweep_downwind_limit_m: float | None = None

    def __post_init__(self) -> None:
        check_positive("after_s", self.after_s)
        for key in ("sweep_upwind_limit_m", "sweep_downwind_limit_m"):
            if getattr(self, key) is not None:
                check_positive(key, getattr(self, key), allow_zero=True)


@dataclass(frozen=True)
class Geofence:
    """A vertical cylinder: ``radius_m`` around ``center_ned_m`` (north, east; default the
    take-off point), up to ``max_altitude_m``. Setpoints are clamped so the pilot never
    commands flight out of it: the outward speed is limited to (distance to the fence -
    margin) / brake_time. Being outside anyway (drift, overshoot) is a breach -> action."""

    radius_m: float = 50.0
    center_ned_m: list[float] | None = None
    max_altitude_m: float = 20.0
    margin_m: float = 1.0
    brake_time_s: float = 1.0
    action: Action = Action.RTL

    def __post_init__(self) -> None:
        check_positive("radius_m", self.radius_m)
        check_positive("max_altitude_m", self.max_altitude_m)
        check_positive("margin_m", self.margin_m, allow_zero=True)
        check_positive("brake_time_s", self.brake_time_s)
        if self.margin_m >= self.radius_m:
            raise ValueError(f"margin_m: must be < radius_m ({self.radius_m}), got {self.margin_m}")
        if self.center_ned_m is not None and (
            len(self.center_ned_m) != 2 or not all(math.isfinite(x) for x in self.center_ned_m)
        ):
            raise ValueError(f"center_ned_m: must be [north, east], got {self.center_ned_m}")

    @property
    def inner_radius_m(self) -> float:
        """How far from the centre setpoints may take the vehicle."""
        return self.radius_m - self.margin_m


@dataclass(frozen=True)
class BatteryRule:
    low_pct: float = 25.0
    action: Action = Action.RTL

    def __post_init__(self) -> None:
        check_range("low_pct", self.low_pct, 0.0, 100.0, hi_open=True)


@dataclass(frozen=True)
class Failsafes:
    """Timeouts are vehicle time, s. (The odour sensor's freshness is ``sensor.stale_s``.)"""

    wind_stale_s: float = 2.0
    # Before the search first navigates, the wind estimate must have been valid, without a
    # break, this long in the air (hovering meanwhile, as the wind failsafe does). An
    # autopilot learns wind only in the air, from drag, starting from zero (PX4 EKF2) or
    # from a near-uninformed prior (ArduPilot EKF3), so its first seconds are a wrong wind
    # (sim/sitl/CONTRACT.md, "Wind estimate"). 0: navigate as soon as it is valid.
    wind_settle_s: float = 0.0
    # An older position (the estimator lost it) -> hold: the geofence needs a live one.
    position_stale_s: float = 1.0
    max_wind_m_s: float = 20.0
    link_timeout_s: float = 3.0
    # How long to wait for a lost link to come back before giving up (exit 3).
    link_restore_wait_s: float = 60.0
    on_link_restored: RestoreAction = RestoreAction.RESUME
    arm_timeout_s: float = 20.0
    takeoff_timeout_s: float = 30.0
    land_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        for n in (
            "wind_stale_s",
            "position_stale_s",
            "max_wind_m_s",
            "link_timeout_s",
            "link_restore_wait_s",
            "arm_timeout_s",
            "takeoff_timeout_s",
            "land_timeout_s",
        ):
            check_positive(n, getattr(self, n))
        check_positive("wind_settle_s", self.wind_settle_s, allow_zero=True)


@dataclass(frozen=True)
class Mission:
    name: str = "mission"
    takeoff_altitude_m: float = 2.0
    search_altitude_m: float = 2.0
    transit: Transit | None = None
    # The odour sensor: detection threshold (None: the world's, filled by plume_pilot.threshold),
    # freshness, hit count and its response (lag_s, or preset / rise_s / decay_s), which the
    # detector compensates.
    sensor: DetectorParams = field(default_factory=DetectorParams)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    arrival: Arrival = field(default_factory=Arrival)
    plume_lost: PlumeLost = field(default_factory=PlumeLost)
    max_mission_time_s: float = 300.0
    geofence: Geofence = field(default_factory=Geofence)
    battery: BatteryRule = field(default_factory=BatteryRule)
    failsafes: Failsafes = field(default_factory=Failsafes)
    end_action: Action = Action.LAND

    def __post_init__(self) -> None:
        if self.plume_lost.action is LostAction.SWEEP and self.search.sweep is None:
            raise ValueError("plume_lost.action: sweep needs search.sweep (the sweep to fly)")
        check_positive("takeoff_altitude_m", self.takeoff_altitude_m)
        check_positive("search_altitude_m", self.search_altitude_m)
        check_positive("max_mission_time_s", self.max_mission_time_s)
        for n in ("takeoff_altitude_m", "search_altitude_m", "arrival.descend_to_m"):
            if (v := self.altitude_of(n)) is not None and v > self.geofence.max_altitude_m:
                raise ValueError(
                    f"{n}: {v} m is above geofence.max_altitude_m ({self.geofence.max_altitude_m} m)"
                )
        if self.transit is not None and self.geofence.center_ned_m is not None:
            c = self.geofence.center_ned_m
            d = math.hypot(self.transit.north_m - c[0], self.transit.east_m - c[1])
            if d > self.geofence.inner_radius_m:
                raise ValueError(
                    f"transit: waypoint is {d:.1f} m from the geofence centre, outside "
                    f"radius_m - margin_m ({self.geofence.inner_radius_m} m)"
                )

    def altitude_of(self, name: str) -> float | None:
        """An altitude key's value by its dotted name (``arrival.descend_to_m``)."""
        obj: object = self
        for part in name.split("."):
            obj = getattr(obj, part)
        return obj  # type: ignore[return-value]  # an altitude key: float or None, by its name

    def tracking_altitude_m(self, plume_found: bool) -> float:
        """The search's altitude: ``arrival.descend_to_m`` once the plume was found, if set."""
        d = self.arrival.descend_to_m
        return d if plume_found and d is not None else self.search_altitude_m


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file; raises :class:`plume_common.dataconf.ConfigError`."""
    return _check_strategy_keys(dataconf.load(Mission, path), str(path))


def mission_from_dict(data: dict, source: str = "<dict>") -> Mission:
    return _check_strategy_keys(dataconf.from_dict(Mission, data, source=source), source)


def _check_strategy_keys(m: Mission, source: str) -> Mission:
    """Keys a file may give only with the strategy that reads them. (Checked on the file, not
    the dataclass: a campaign's baseline or grid may swap the strategy of a mission.)"""
    if m.arrival.max_entropy_bits is not None and m.strategy.navigator.strategy is not Strategy.INFOTAXIS:
        raise ConfigError(
            "the belief's entropy exists only with strategy.navigator.strategy infotaxis, "
            f"not {m.strategy.navigator.strategy.value}",
            "arrival.max_entropy_bits",
            source,
        )
    return m


def check_flyable(mission: Mission) -> None:
    """Refuse a mission that cannot be flown as it is (before connecting): today, one whose
    detection threshold was left to a world that nobody filled in."""
    if mission.sensor.threshold is None:
        raise ConfigError(
            "not set: give the odour sensor's calibrated detection level (or, in a "
            "simulation, fill in the world's with plume_pilot.threshold.mission_in_world)",
            key="sensor.threshold",
        )
