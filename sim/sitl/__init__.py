"""SITL autopilot stand-in: a MAVLink vehicle and odour sensor fed by sim.wind/sim.plume.

``SitlAutopilot`` is the sans-I/O core (``handle(msg)``, ``step(dt_s)``); ``sim.sitl.io_loop``
puts it on UDP sockets with a sim clock (``--speed``/``--lockstep``).
"""

from sim.sitl.autopilot import SitlAutopilot
from sim.sitl.scenario import (
    BatteryParams,
    FaultParams,
    HomeParams,
    LinkDrop,
    ModeTakeover,
    Scenario,
    SensorParams,
    VehicleParams,
)

__all__ = [
    "SitlAutopilot",
    "BatteryParams",
    "FaultParams",
    "HomeParams",
    "LinkDrop",
    "ModeTakeover",
    "Scenario",
    "SensorParams",
    "VehicleParams",
]
