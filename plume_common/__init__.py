"""What the pilot (``plume_pilot``) and the world (``sim``) both speak, so neither has to
import the other: MAVLink 2 signing (``signing``), a datagram's MAVLink frames
(``mavlink_frames``), connection strings (``connection``), strict YAML into frozen dataclasses
(``dataconf``), the bundled files of ``missions/`` (``resources``), the odour sensors'
response presets the SITL models and the mission's detector compensates
(``sensor_presets``), the error a parameter out of range raises (``errors``), and the
command lines' help layout (``cli``).

Imports neither ``plume_pilot`` nor ``sim`` (tests/test_architecture.py checks it): a real
flight takes what it shares with the SITL from here and never loads the simulator.
"""
