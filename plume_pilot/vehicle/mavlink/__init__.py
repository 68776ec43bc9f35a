"""pymavlink backend for PX4 and ArduPilot.

Modules: ``clock`` (the injected host clock and the vehicle-time estimate), ``link``
(the connection, the tlog, the receiver thread; its connection strings are
``plume_common.connection``'s, re-exported here), ``decode`` (pure:
message -> vehicle state -> telemetry), ``stream`` (the vehicle-time setpoint stream),
``commands`` (commands, acks, modes) and ``vehicle`` (the ``MavlinkVehicle`` façade).
"""

from plume_common.connection import check_resolves, normalize_url
from plume_pilot.vehicle.mavlink.clock import HostClock, ManualClock, SystemClock, VehicleClock
from plume_pilot.vehicle.mavlink.decode import (
    COPTER,
    COPTER_MODES,
    COPTER_NEUTRAL,
    LANDED,
    PX4_AUTO_SUB,
    PX4_MAIN,
    PX4_MODES,
    copter_mode,
    mavlink,
    px4_mode,
    wind_from_ardupilot,
)
from plume_pilot.vehicle.mavlink.stream import VELOCITY_ONLY_MASK
from plume_pilot.vehicle.mavlink.vehicle import MavlinkVehicle

__all__ = [
    "COPTER",
    "COPTER_MODES",
    "COPTER_NEUTRAL",
    "LANDED",
    "PX4_AUTO_SUB",
    "PX4_MAIN",
    "PX4_MODES",
    "VELOCITY_ONLY_MASK",
    "HostClock",
    "ManualClock",
    "MavlinkVehicle",
    "SystemClock",
    "VehicleClock",
    "check_resolves",
    "copter_mode",
    "mavlink",
    "normalize_url",
    "px4_mode",
    "wind_from_ardupilot",
]
