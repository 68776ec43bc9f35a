"""The check both retirement-count test files run: the compiled count against numpy's."""

from __future__ import annotations

import numpy as np

from sim import kernels
from sim.plume import PuffField


def assert_counts_agree(pf: PuffField, n_steps: int, every: int, skip: int = 0, dt_s: float = 0.05) -> None:
    """Step ``pf`` ``n_steps`` times, retiring by hand: at every ``every``-th step from
    ``skip`` on, the compiled count (the backend left set) must be numpy's, and those puffs
    are dropped. Both outcomes (some to retire, none) must have been met."""
    pf._next_retire_s = np.inf  # retired here, by the counts under test
    counts = []
    for k in range(n_steps):
        pf.step(dt_s)
        if k < skip or k % every:
            continue
        kernels.set_backend("numpy")
        want = pf.n_retirable()
        kernels.set_backend("compiled")
        assert pf.n_retirable() == want
        pf._drop_oldest(want)
        counts.append(want)
    assert max(counts) >= 1 and min(counts) == 0  # both outcomes were tested
