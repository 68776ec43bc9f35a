"""Missions: the YAML schema (:mod:`.schema`), the rules (:mod:`.rules`), the search's
decisions (:mod:`.search`) and the runner that flies one (:mod:`.runner`).

A mission is: arm, take off, optionally fly to a transit waypoint, then search the plume
with the navigator until a rule ends the flight, then the end action. The pilot never
knows where the source is, so arrival is declared from the odour itself: leaving the
plume upwind, re-entering it, and finding its upwind edge where it was (:mod:`.source`, on
:mod:`.upwind_edge` in :mod:`.wind_frame`).
"""

from plume_pilot.mission.executor import MissionRunner
from plume_pilot.mission.outcome import MissionEnd, MissionResult, Outcome
from plume_pilot.mission.rules import (
    PlumeLostRule,
    WideCast,
    altitude_hold_down_m_s,
    arming_retryable,
    clamp_to_geofence,
    geofence_breached,
    geofence_distance_m,
    line_hold_velocity,
    transit_velocity,
)
from plume_pilot.mission.sample import SAMPLE_FIELDS, MissionPhase, Sample, sample_values
from plume_pilot.mission.schema import (
    Action,
    Arrival,
    BatteryRule,
    Failsafes,
    Geofence,
    LostAction,
    Mission,
    PlumeLost,
    RestoreAction,
    SearchConfig,
    StrategyConfig,
    SweepConfig,
    Transit,
    WideCastConfig,
    check_flyable,
    load_mission,
    mission_from_dict,
)
from plume_pilot.mission.search import PlumeSearch
from plume_pilot.mission.source import ArrivalPhase, ArrivalRule
from plume_pilot.mission.sweep import CrosswindSweep, leg_length_m, sweep_waypoint
from plume_pilot.mission.upwind_edge import SourceEstimate, UpwindEdge
from plume_pilot.mission.wind_frame import WindFrame, leash_velocity

__all__ = [
    "SAMPLE_FIELDS",
    "Action",
    "Arrival",
    "ArrivalPhase",
    "ArrivalRule",
    "CrosswindSweep",
    "BatteryRule",
    "Failsafes",
    "Geofence",
    "LostAction",
    "Mission",
    "MissionEnd",
    "MissionPhase",
    "MissionResult",
    "MissionRunner",
    "Outcome",
    "PlumeLost",
    "PlumeLostRule",
    "PlumeSearch",
    "RestoreAction",
    "Sample",
    "SearchConfig",
    "SourceEstimate",
    "StrategyConfig",
    "SweepConfig",
    "Transit",
    "UpwindEdge",
    "WideCast",
    "WideCastConfig",
    "WindFrame",
    "altitude_hold_down_m_s",
    "arming_retryable",
    "check_flyable",
    "clamp_to_geofence",
    "geofence_breached",
    "geofence_distance_m",
    "leash_velocity",
    "leg_length_m",
    "line_hold_velocity",
    "load_mission",
    "mission_from_dict",
    "sweep_waypoint",
    "transit_velocity",
    "sample_values",
]
