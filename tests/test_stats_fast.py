"""The fast virtual-plume measurement's pieces (``sim.stats._mean_fast``) against references."""

from __future__ import annotations

import numpy as np
import pytest

from sim import kernels, stats
from sim.plume import PlumeParams, PuffField, reference_threshold
from sim.wind import WindField, WindParams


def _views(wind: WindParams, plume: PlumeParams, n_f: int = 3) -> tuple[PuffField, list[PuffField]]:
    rngs = [np.random.default_rng([9, f]) for f in range(n_f)]
    pf = PuffField(plume, WindField(wind, rngs, 300.0))
    return pf, pf.run(0.05, 2600, range(1000, 2600, 23))


def _stack(pf: PuffField, views: list[PuffField]) -> tuple:
    n_p = np.array([v.n_puffs for v in views], dtype=np.int64)
    toff = np.concatenate([[0], np.cumsum(n_p)])
    amp, ih, iz = pf.terms_at(np.concatenate([v.t_s - v.release_t_s for v in views]))
    px = np.concatenate([v.xy[:, :, 0].ravel() for v in views])
    py = np.concatenate([v.xy[:, :, 1].ravel() for v in views])
    return px, py, toff, amp, ih, iz, pf.n_fields


CASES = {
    "meander+gusts": (WindParams(meander_amplitude_m_s=0.1, gust_amplitude=0.4), PlumeParams()),
    # Dense overlapping puffs (> 128 a sample: pairwise sums of several leaves).
    "dense": (WindParams(turbulence_intensity=0.05), PlumeParams(release_period_s=0.2)),
}


@pytest.mark.parametrize("name", CASES)
def test_stacked_terms_and_exact_mean_are_the_per_sample_reference(name: str, compiled: None) -> None:
    pf, views = _views(*CASES[name])
    stack = _stack(pf, views)
    toff = stack[2]
    for s in (0, len(views) // 2, len(views) - 1):
        want = views[s].puff_terms()
        for got, w in zip(stack[3:6], want, strict=True):
            assert np.array_equal(got[toff[s] : toff[s + 1]], w)
    # Stations near the puffs, far off them (only tiny or no terms) and far downwind.
    rng = np.random.default_rng(1)
    q = np.concatenate(
        [np.stack([rng.uniform(0, 40, 60), rng.uniform(-3, 3, 60)], 1), [[10.0, 60.0], [120.0, 0.0]]]
    )
    samples = len(views) * pf.n_fields
    ref = stats._exact_mean_reference(views, q, 0.0, samples)
    assert np.array_equal(stats._exact_mean(pf, views, stack, q, 0.0, samples), ref)
    if name == "dense":
        assert views[-1].n_puffs > 128


def test_exact_mean_resolves_rows_the_bound_leaves_open(
    compiled: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the bound taken for far more terms (every one below exp(-20)), many rows are left
    open and summed again with numpy's exp: still the reference's bits."""
    pf, views = _views(*CASES["meander+gusts"])
    stack = _stack(pf, views)
    opened = []
    monkeypatch.setattr(stats, "_EXP_TINY", 20.0)
    monkeypatch.setattr(stats, "_SMALLEST_NORMAL", float(np.exp(-20.0)))

    from sim import _measure_kernels as c

    sums = c.stacked_row_sums

    def spy(*a):
        out = sums(*a)
        opened.append(int(out[1].sum()))
        return out

    monkeypatch.setattr(c, "stacked_row_sums", spy)
    q = np.stack([np.linspace(4, 30, 40), np.linspace(-2, 2, 40)], 1)
    samples = len(views) * pf.n_fields
    ref = stats._exact_mean_reference(views, q, 0.0, samples)
    assert np.array_equal(stats._exact_mean(pf, views, stack, q, 0.0, samples), ref)
    assert sum(opened) > 0


@pytest.mark.parametrize("name", CASES)
def test_grid_approximation_is_the_dense_sum_to_rounding(name: str, compiled: None) -> None:
    """Far inside the 1e-9 band the measurement decides by, on a uniform row of stations
    (the y recurrence) as on an uneven one (exp at each station)."""
    pf, views = _views(*CASES[name])
    xs = np.arange(2.0, 30.0, 1.0)
    uniform = np.arange(-3.0, 3.001, 0.05)
    uneven = np.sort(np.random.default_rng(0).uniform(-3, 3, 90))
    for ys in (uniform, uneven):
        _grid_against_dense(pf, views, xs, ys)


def _grid_against_dense(pf: PuffField, views: list[PuffField], xs: np.ndarray, ys: np.ndarray) -> None:
    px, py, toff, amp, ih, iz, n_f = _stack(pf, views)
    thr = pf.threshold
    n_p = np.diff(toff)
    rc = kernels.cutoff_radii(amp, ih, np.repeat(thr * 1e-12 / np.maximum(n_p, 1), n_p))
    approx = np.zeros((xs.size, ys.size))
    stats.grid_concentration_add(px, py, toff, amp, ih, 0.0 * iz, rc, xs, ys, approx)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    q = np.stack([gx.ravel(), gy.ravel()], 1)
    dense = sum(v.concentration_same_points(q).sum(axis=0) for v in views).reshape(gx.shape)
    assert dense.max() > 10 * thr
    np.testing.assert_allclose(approx, dense, rtol=1e-11, atol=1e-12 * thr * len(views))


@pytest.mark.parametrize("name", CASES)
def test_fast_measurement_is_the_reference_loop(name: str) -> None:
    """The whole measurement, compiled against the numpy reference loop (meander and gusts
    on, three fields, dense puffs): the isoline and the summary, bit for bit."""
    was = kernels.backend()
    out = {}
    try:
        for backend in ("compiled", "numpy"):
            kernels.set_backend(backend)
            wind, plume = CASES[name]
            rngs = [np.random.default_rng([5, f]) for f in range(3)]
            out[backend] = stats.measure_virtual_plume(
                PuffField(plume, WindField(wind, rngs, 100.0)),
                threshold=reference_threshold(plume),
                duration_s=15.0,
                dt_s=0.05,
                spin_up_s=20.0,
                x_m=np.array([4.0, 9.0, 14.0]),
                y_m=np.arange(-2, 2.001, 0.04),
                sample_every_s=0.35,
            )
    finally:
        kernels.set_backend(was)
    a, b = out["compiled"], out["numpy"]
    assert np.all(b.half_width_m > 0)
    assert a.summary() == b.summary()
    for f in ("y_low_m", "y_high_m", "half_width_m", "truncated"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
