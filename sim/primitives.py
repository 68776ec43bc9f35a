"""The plume's compiled primitives, public for compiled code outside ``sim``.

A compiled twin of the world built elsewhere (``plume_pilot.experiment``'s fused loop and
its streamed metrics) stays the reference's bit for bit only by calling the very functions
``sim`` calls, so it takes them from here (numba dispatchers: call them from compiled code
or from Python). Importing this module loads numba (~0.7 s), as ``sim.kernels`` does only
on first use.

* :func:`mean_wind`: ``sim.wind.WindField.mean`` of one field at one time.
* :func:`advect_field`: one field's live puffs over one step (Eq. 2), from given draws.
* :func:`retire_count`: ``sim.retire.n_retirable``'s count, with its close-call band
  (inputs: ``sim.plume.PuffField.retirement_inputs``).
* :func:`pairwise_sum`: numpy's summation order, for sums that must equal numpy's.

Each is pinned against its numpy reference by sim's own tests (``tests/test_kernels.py``,
``tests/test_retire_fast.py``, ``tests/test_plume_run.py``).
"""

from sim._compiled import advect_field, mean_wind, pairwise_sum, retire_count

__all__ = ["advect_field", "mean_wind", "pairwise_sum", "retire_count"]
