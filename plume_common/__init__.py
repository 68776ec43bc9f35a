"""What the pilot (``plume_pilot``) and the world (``sim``) both speak, so neither has to
import the other: MAVLink 2 signing (``signing``), the odour sensors' response presets the
SITL models and the mission's detector compensates (``sensor_presets``), and the error a
parameter out of range raises (``errors``).

Imports neither ``plume_pilot`` nor ``sim`` (tests/test_architecture.py checks it): a real
flight takes what it shares with the SITL from here and never loads the simulator.
"""
