"""The simulated world: wind, puff plume and the SITL autopilot stand-in.

Nothing here imports from :mod:`plume_pilot`; the pilot must never depend on the world.
"""
