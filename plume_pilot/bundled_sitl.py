"""The bundled SITL as the pilot's faces set it up (the demo, the campaign, the benches, the
test harness): the scenario loaded from a file, the world's detection threshold and the
runner, from the SITL's own library ``sim.sitl.launch``."""

from __future__ import annotations

from plume_pilot import threshold
from plume_pilot.mission.belief import check_belief_reach
from plume_pilot.mission.schema import Mission
from sim.sitl.launch import build_runner, load_scenario
from sim.sitl.scenario import Scenario
from sim.sitl.world import PlumeFrame

__all__ = ["LOCKSTEP_IDLE_S", "belief_reach_error", "build_runner", "load_scenario", "world_threshold"]

# Wall seconds a lockstep SITL started by a campaign or the soak waits for a stalled pilot
# before running on without it (the SITL's own default, 1 s, lets a loaded machine change a
# flight that should be its seed's alone).
LOCKSTEP_IDLE_S = 30.0


def world_threshold(scenario: Scenario) -> float:
    """The detection threshold of the scenario's world, for a mission that leaves it
    (``plume_pilot.threshold``, its one owner)."""
    return threshold.world_threshold(scenario.world)


def belief_reach_error(mission: Mission, scenario: Scenario) -> tuple[str, str] | None:
    """Why ``mission``'s infotaxis belief cannot hold the scenario's source from where the
    search begins (its transit point, else the vehicle's start): the mission key and the
    reason; None if it can, or if the mission flies no belief."""
    t = mission.transit
    start = (t.north_m, t.east_m) if t is not None else tuple(scenario.vehicle_start_ned_m[:2])
    x, y = PlumeFrame(scenario.wind_from_deg, tuple(scenario.source_ned_m[:2])).to_plume(*start)
    return check_belief_reach(mission.strategy.navigator, x, y)
