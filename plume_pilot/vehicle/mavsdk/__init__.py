"""MAVSDK backend for PX4 and ArduPilot (the ``mavsdk`` 4.x binding, an optional
dependency: ``pip install 'plume-pilot[mavsdk]'``).

Modules: ``messages`` (MAVSDK's MavlinkDirect messages made readable by the pymavlink
backend's pure decoder; MAVSDK's connection strings), ``log`` (libmavsdk's own log lines into
a file of the flight's logs) and ``vehicle`` (the ``MavsdkVehicle`` façade). Importing this
package does not import ``mavsdk``; making a vehicle does.
"""

from plume_pilot.vehicle.mavsdk.messages import DirectMessage, mavsdk_url
from plume_pilot.vehicle.mavsdk.vehicle import MavsdkVehicle

__all__ = ["DirectMessage", "MavsdkVehicle", "mavsdk_url"]
