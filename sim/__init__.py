"""The simulated world: wind, puff plume and the SITL autopilot stand-in.

Modules: ``config`` (the world's parameters), ``wind`` (Eq. (3)), ``plume`` (the puff plume,
Eq. (1)-(2)), ``vertical`` (the puffs' vertical spread), ``retire`` (retiring the oldest
puffs), ``kernels`` (compiled inner loops with their numpy references; the numba modules
``_compiled``, ``_pcg64`` and ``_measure_kernels`` are imported on first use), ``fastpath`` and
``primitives`` (the public seam for fast paths outside ``sim``), ``stats`` (the virtual
plume), ``intermittency`` (a fixed sensor's odour statistics); the subpackage ``sitl``.

Nothing here imports from :mod:`plume_pilot`; the pilot must never depend on the world.

Fast paths built outside ``sim`` (the experiment's compiled loop) use only its public
seam, never a ``sim._x`` module or a private name (``tests/test_architecture.py``):
the rules' constants in :mod:`sim.plume` and :mod:`sim.retire`,
``PuffField.retirement_inputs``, the field's clocks and the status loop's way back into
numpy in :mod:`sim.fastpath`, and the compiled primitives in :mod:`sim.primitives`.
"""
