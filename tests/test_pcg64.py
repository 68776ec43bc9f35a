"""sim._pcg64: several PCG64 generators' normals drawn together are each generator's own
``Generator.normal`` draw for draw, and leave it in the same state."""

from __future__ import annotations

import numpy as np
import pytest

from sim import _pcg64


@pytest.mark.parametrize("n_gen", [1, 2, 3, 4, 7, 10])
def test_normals_drawn_together_are_each_generators_own(n_gen: int) -> None:
    # 300k draws a generator: the ziggurat's slow paths (a rejected wedge, the tail of
    # table entry 0) come up hundreds of times.
    n = 300_000
    mine = [np.random.default_rng([n_gen, k]) for k in range(n_gen)]
    ref = [np.random.default_rng([n_gen, k]) for k in range(n_gen)]
    out = np.empty((n_gen, n))
    assert _pcg64.supports(mine)
    _pcg64.normal_fill(mine, 0.37, out)
    for k in range(n_gen):
        want = ref[k].normal(0.0, 0.37, n)
        assert np.array_equal(out[k], want)
        assert mine[k].bit_generator.state == ref[k].bit_generator.state
        assert mine[k].normal(size=3).tolist() == ref[k].normal(size=3).tolist()
    # The tails were exercised (|z| beyond the ziggurat's last layer, r = 3.654).
    assert np.count_nonzero(np.abs(out) > 0.37 * 3.6541528853610088) > 10


def test_other_bit_generators_are_not_supported() -> None:
    assert not _pcg64.supports([np.random.default_rng(1), np.random.Generator(np.random.Philox(1))])
