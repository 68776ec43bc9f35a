"""The compiled retirement count (``sim._compiled.retire_count``: each field's window
gathered by a scan, no sort) retires exactly the puffs numpy's count does."""

from __future__ import annotations

import numpy as np
import pytest
from retire_util import assert_counts_agree

from sim import kernels, retire
from sim.plume import PlumeParams, PuffField
from sim.wind import WindField, WindParams


@pytest.mark.parametrize(
    ("wind", "plume"),
    [
        (WindParams(meander_amplitude_m_s=0.2, gust_amplitude=0.5), PlumeParams()),
        # Growth power p = 3.5 (pow, not the cube) and p = 2.5.
        (WindParams(turbulence_intensity=0.3), PlumeParams(growth_exponent_z=1.5)),
        (WindParams(turbulence_intensity=0.3), PlumeParams(growth_exponent_h=1.2, vertical_ratio=0.8)),
        # Dense overlapping puffs: the bound sums many neighbours.
        (WindParams(turbulence_intensity=0.2), PlumeParams(release_period_s=0.25)),
    ],
)
def test_compiled_count_is_numpys_at_every_check(wind: WindParams, plume: PlumeParams, backend: None) -> None:
    kernels.set_backend("compiled")
    kernels.warm_up()
    rngs = [np.random.default_rng([2, f]) for f in range(5)]
    assert_counts_agree(PuffField(plume, WindField(wind, rngs, 300.0)), 5000, every=10, skip=600)


def test_compiled_bound_is_numpys_to_rounding(backend: None) -> None:
    """The bound itself, against numpy's (``sim.retire._total_below``'s arithmetic), for
    every puff of a field: within 1e-12 relative, far inside the 1e-9 decision band."""
    kernels.set_backend("compiled")
    kernels.warm_up()
    rngs = [np.random.default_rng([3, f]) for f in range(4)]
    pf = PuffField(PlumeParams(), WindField(WindParams(meander_amplitude_m_s=0.1), rngs, 300.0))
    for _ in range(2400):
        pf.step(0.05)
    amp, ih, _ = pf._terms()
    sh = np.sqrt(0.5 / ih)
    reach = retire.reach_m(amp, sh, 1e-12 * pf.threshold)
    x = pf.xy[:, :, 0]
    order = np.argsort(x, axis=1, kind="stable")
    xs = np.take_along_axis(x, order, axis=1)
    edges = retire.cell_edges(24)
    p, floor = pf._growth_power(), pf.n_puffs * 1e-12 * pf.threshold
    checked = 0
    for n in range(pf.n_puffs - 1):
        w = reach[n]
        if not w > 0:
            continue
        got = kernels.retire_bound(x, n, w, float(reach.max()), edges, amp, sh, p, floor)
        # numpy's bound (its largest cell, over fields) lies within 1e-12 of it.
        args = (x[:, n], w, float(reach.max()), edges, amp, sh, order, xs, p, floor)
        assert retire._total_below(*args, got * (1 + 1e-12)), n
        assert not retire._total_below(*args, got * (1 - 1e-12)), n
        checked += 1
    assert checked > 50
