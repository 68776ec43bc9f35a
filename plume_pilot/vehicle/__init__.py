"""The Vehicle interface (``base``) and its backends: pymavlink for PX4 / ArduPilot
(``mavlink``), MAVSDK for the same (``mavsdk``, optional), and an in-process fake with an
injected clock for tests (``fake``)."""

from plume_pilot.vehicle.base import (
    Autopilot,
    CommandRejected,
    ConnectTimeout,
    LandedState,
    LinkLost,
    LogWriteFailed,
    Mode,
    Telemetry,
    Vehicle,
    VehicleError,
)

DEFAULT_CONNECT = "udpin:0.0.0.0:14540"

__all__ = [
    "Autopilot",
    "CommandRejected",
    "ConnectTimeout",
    "DEFAULT_CONNECT",
    "LandedState",
    "LinkLost",
    "LogWriteFailed",
    "Mode",
    "Telemetry",
    "Vehicle",
    "VehicleError",
]
