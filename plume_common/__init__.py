"""What the pilot (``plume_pilot``) and the world (``sim``) both speak, so neither has to
import the other: MAVLink 2 signing (``plume_common.signing``).

Imports neither ``plume_pilot`` nor ``sim`` (tests/test_architecture.py checks it): a real
flight takes what it shares with the SITL from here and never loads the simulator.
"""
