"""The odour sensor's threshold where a simulation leaves it to the world: its one owner.

``sensor.threshold`` unset (``None``) in a mission or an experiment means "the world's":
the reference threshold of the simulated world's plume (``sim.plume.reference_threshold``,
the peak of the puff one second of emission makes, over a unit volume). It is filled here
and nowhere else: the experiment's groups, batches, snapshot and recorded configuration
call :func:`sensor_in_world`; the faces that fly a mission in the bundled SITL (the demo,
the campaign's cells, the testing harness, the soak, flight and infotaxis benchmarks) call
:func:`mission_in_world` with the scenario's world; what measures the world at that level
(the infotaxis fit, the report's backdrop, ``plume_pilot.bundled_sitl.world_threshold``) calls
:func:`world_threshold`. A real flight has no world to fill it from:
``plume_pilot.mission.check_flyable`` refuses a mission that left it unset.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from plume_pilot.detector import DetectorParams
from sim.config import WorldConfig
from sim.plume import reference_threshold

if TYPE_CHECKING:
    from plume_pilot.mission.schema import Mission


def world_threshold(world: WorldConfig) -> float:
    """The detection threshold a sensor left to ``world`` gets: its plume's reference
    threshold (mass per m^3)."""
    return reference_threshold(world.plume)


def sensor_in_world(sensor: DetectorParams | None, world: WorldConfig) -> DetectorParams:
    """``sensor`` (default: ``DetectorParams()``) with :func:`world_threshold` where its
    threshold was left unset; a stated threshold is kept."""
    return (DetectorParams() if sensor is None else sensor).with_threshold(world_threshold(world))


def mission_in_world(mission: Mission, world: WorldConfig) -> Mission:
    """``mission`` with its sensor as :func:`sensor_in_world` fills it."""
    return dataclasses.replace(mission, sensor=sensor_in_world(mission.sensor, world))
