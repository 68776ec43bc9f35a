"""The simulated world: wind, puff plume and the SITL autopilot stand-in.

Nothing here imports from :mod:`plume_pilot`; the pilot must never depend on the world.

Fast paths built outside ``sim`` (the experiment's compiled loop) use only its public
seam, never a ``sim._x`` module or a private name (``tests/test_architecture.py``):
the rules' constants in :mod:`sim.plume` and :mod:`sim.retire`,
``PuffField.retirement_inputs``, the field's clocks and the status loop's way back into
numpy in :mod:`sim.fastpath`, and the compiled primitives in :mod:`sim.primitives`.
"""
