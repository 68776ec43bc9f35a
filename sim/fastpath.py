"""The world's public seam for compiled fast paths built outside ``sim``.

A compiled twin of the world (``plume_pilot.experiment``'s fused loop) runs the puffs of a
``sim.plume.PuffField`` in its own buffers and must stay the field's own steps bit for bit,
so it needs what the field uses inside. This is what it may take; nothing outside ``sim``
imports a ``sim._x`` module or reads a private name of ``sim`` (``tests/test_architecture.py``).

* The rules' constants, public where the rules are: ``sim.plume.NORM``, ``EXACT_BAND``,
  ``NEGLIGIBLE``, ``RETIRE_MARGIN``, ``RETIRE_CELLS``, ``RETIRE_EVERY_S``;
  ``sim.retire.CLOSE_CALL``, ``sim.retire.cell_edges``.
* The retirement count's inputs: ``PuffField.retirement_inputs`` (``sim.retire.RetireInputs``).
* The field's clocks (next release index, next retirement time): :func:`clocks`.
* The status loop's way back into numpy: a compiled loop over buffers stops with a status
  and numpy decides. :func:`load_puffs` puts the live buffer slice back into the field
  (``sim.kernels.advance_puffs``, under ``PuffField.run``, and the fused loop both load
  through it), and :func:`retire_from_buffers` is the retirement status (load, then count
  what numpy retires).
* The compiled primitives themselves: ``sim.primitives`` (apart, so that this module loads
  no numba).

The field is duck-typed here (``Any``): ``sim.kernels``, which ``sim.plume`` imports,
imports this module.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class PuffClocks(NamedTuple):
    """A puff field's clocks: the index of its next release (release ``i`` is at
    ``i * release_period_s``) and the time of its next retirement, s."""

    next_release: int
    next_retire_s: float


def clocks(field: Any) -> PuffClocks:
    """The clocks of ``field`` (a ``sim.plume.PuffField``), for a loop that continues it."""
    return PuffClocks(int(field._next_release), float(field._next_retire_s))


def load_puffs(field: Any, pxy: np.ndarray, rel_t: np.ndarray, ps: int, pe: int, t_s: float) -> None:
    """Set ``field``'s puffs from a compiled loop's buffers: its time ``t_s`` and the live
    puffs ``ps:pe`` of ``pxy`` (F, cap, 2) and ``rel_t`` (cap,), copied (the loop goes on
    writing its buffers)."""
    field.t_s = float(t_s)
    field.release_t_s = rel_t[ps:pe].copy()
    field.xy = pxy[:, ps:pe].copy()


def retire_from_buffers(field: Any, pxy: np.ndarray, rel_t: np.ndarray, ps: int, pe: int, t_s: float) -> int:
    """The retirement status of a compiled loop: ``field`` loaded from the buffers
    (:func:`load_puffs`), then how many of its oldest puffs numpy retires
    (``PuffField.n_retirable``); the loop drops that many from ``ps``."""
    load_puffs(field, pxy, rel_t, ps, pe, t_s)
    return int(field.n_retirable())
