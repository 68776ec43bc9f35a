"""The compiled concentration kernel against its numpy reference (``sim.kernels``).

What must hold: detections (``c >= C*`` after the plume's exact band) identical from both
backends and equal to the brute-force reference; concentrations equal to rounding (a bound
far inside the exact band); whole flights identical, byte for byte, with meander and gusts on.
"""

from __future__ import annotations

import numpy as np
import pytest
from retire_util import assert_counts_agree

from plume_pilot.experiment import ExperimentSpec, StartRegion, make_batches, resolve_groups, run_batch
from sim import kernels
from sim.config import WorldConfig
from sim.plume import EXACT_BAND, PuffField, reference_concentration
from sim.wind import WindField, WindParams


def _field(wind: WindParams, n_fields: int, t_s: float, seed: int) -> PuffField:
    world = WorldConfig(wind=wind)
    w = WindField(world.wind, [np.random.default_rng(seed + i) for i in range(n_fields)], 300.0)
    pf = PuffField(world.plume, w)
    for _ in range(int(round(t_s / world.dt_s))):
        pf.step(world.dt_s)
    return pf


def _both(pf: PuffField, field: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name in ("numpy", "compiled"):
        kernels.set_backend(name)
        out.append(pf.concentration_points(field, xy))
    return out[0], out[1]


def _raw(pf: PuffField, field: np.ndarray, xy: np.ndarray, name: str) -> np.ndarray:
    """The window sum alone (no exact re-summation), from one backend."""
    kernels.set_backend(name)
    amp, ih, iz = pf._terms()
    rc = kernels.cutoff_radii(amp, ih, pf.threshold * (1e-3 * EXACT_BAND / pf.n_puffs))
    return kernels.points_concentration(
        pf.xy[:, :, 0], pf.xy[:, :, 1], amp, ih, iz, rc, field, xy[:, 0], xy[:, 1], 0.0
    )


WINDS = {
    # Low TI: narrow, slowly growing puffs, ~200 live per field, densely overlapping.
    "dense": WindParams(turbulence_intensity=0.05),
    "default": WindParams(),
    "meander+gusts": WindParams(meander_amplitude_m_s=0.1, gust_amplitude=0.4),
}


@pytest.mark.parametrize("name", list(WINDS))
def test_window_sums_agree_to_rounding_and_detections_exactly(name: str, backend: None) -> None:
    pf = _field(WINDS[name], n_fields=4, t_s=60.0, seed=11)
    rng = np.random.default_rng(3)
    k = 4000
    field = rng.integers(0, pf.n_fields, k)
    # Half the points right on puff centres (dense, overlapping sums), half scattered.
    j = rng.integers(0, pf.n_puffs, k)
    on = pf.xy[field, j] + rng.normal(0, 0.05, (k, 2))
    off = np.stack([rng.uniform(-1, 40, k), rng.uniform(-3, 3, k)], 1)
    xy = np.where((np.arange(k) % 2 == 0)[:, None], on, off)
    a, b = _raw(pf, field, xy, "numpy"), _raw(pf, field, xy, "compiled")
    thr = pf.threshold
    # Left out by the compiled skip: < P * floor = 1e-3 * band * C*; rounding: ~P ulps.
    tol = 1e-3 * EXACT_BAND * thr + 1e-13 * np.maximum(a, b)
    assert np.all(np.abs(a - b) <= tol)
    assert (a > thr).sum() > 100 and (a < thr).sum() > 100  # both sides of C* are exercised
    ca, cb = _both(pf, field, xy)
    assert np.array_equal(ca >= thr, cb >= thr)
    # ... and they are the brute-force reference's answer, on a sample of points.
    for i in range(0, k, 37):
        ref = reference_concentration(pf, int(field[i]), xy[i], 0.0)
        assert (cb[i] >= thr) == (ref >= thr)


def test_points_on_the_threshold_get_the_exact_answer(backend: None) -> None:
    pf = _field(WINDS["default"], n_fields=2, t_s=40.0, seed=5)
    thr = pf.threshold
    rng = np.random.default_rng(9)
    # Walk outwards from puff centres to where the exact sum crosses C*, by bisection on
    # the reference itself; then probe a hair either side of the crossing.
    pts, fld = [], []
    for _ in range(12):
        f = int(rng.integers(0, pf.n_fields))
        c0 = pf.xy[f, int(rng.integers(0, pf.n_puffs))]
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        if reference_concentration(pf, f, c0, 0.0) < thr:
            continue
        lo, hi = 0.0, 20.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if reference_concentration(pf, f, c0 + mid * d, 0.0) >= thr:
                lo = mid
            else:
                hi = mid
        for r in (lo, hi, lo * (1 - 1e-12), hi * (1 + 1e-12)):
            pts.append(c0 + r * d)
            fld.append(f)
    assert len(pts) >= 16
    xy, field = np.array(pts), np.array(fld)
    ca, cb = _both(pf, field, xy)
    ref = np.array([reference_concentration(pf, int(f), p, 0.0) for f, p in zip(field, xy, strict=True)])
    assert np.array_equal(ca >= thr, ref >= thr)
    assert np.array_equal(cb >= thr, ref >= thr)
    # The probes do straddle C* (the test would be vacuous otherwise).
    assert (ref >= thr).any() and (ref < thr).any()


def test_empty_inputs(backend: None) -> None:
    pf = _field(WINDS["default"], n_fields=2, t_s=5.0, seed=1)
    for name in kernels.BACKENDS:
        kernels.set_backend(name)
        assert pf.concentration_points(np.zeros(0, dtype=int), np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ValueError, match="backend"):
        kernels.set_backend("fortran")


@pytest.mark.parametrize(
    "sweep",
    [
        {"wind.turbulence_intensity": [0.05]},
        {"wind.meander_amplitude_m_s": [0.2], "wind.gust_amplitude": [0.5]},
    ],
)
def test_whole_flights_identical_from_both_backends(sweep: dict, backend: None) -> None:
    spec = ExperimentSpec(
        name="k",
        sweep=sweep,
        n_fields=3,
        fliers_per_field=40,
        time_limit_s=60.0,
        start=StartRegion(4.0, 10.0, 0.5),
        sample_paths=3,
    )
    groups = resolve_groups(spec)
    batch = make_batches(spec, groups)[0]
    res = {}
    for name in ("numpy", "compiled"):
        kernels.set_backend(name)
        r = run_batch(spec, groups[0], batch, seed=2018)
        r.pop("compute_s")
        res[name] = r
    assert sum(row["started"] for row in res["numpy"]["rows"]) > 20
    # Rows hold positions (crossing y, lengths, times) and detection counts: equal, not close.
    # repr: NaN (a flight that never crossed) is not == itself, but its repr is.
    assert repr(res["numpy"]) == repr(res["compiled"])


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.Philox, np.random.MT19937])
def test_compiled_normals_are_numpys_draw_for_draw(bit_generator: type, backend: None) -> None:
    """``kernels.normal_fill`` (numba's ziggurat) gives ``Generator.normal``'s numbers and
    leaves the generator where numpy leaves it, in chunks of any size, interleaved with
    numpy's own draws; millions of draws reach the ziggurat's rare tail and wedge paths."""
    from sim import _compiled as compiled

    kernels.set_backend("compiled")
    kernels.warm_up()
    for seed in range(3):
        ref = np.random.Generator(bit_generator(seed))
        fast = np.random.Generator(bit_generator(seed))
        for n in (1, 7, 4096, 1_000_003, 3):
            want = ref.normal(0.0, 0.17, n)
            got = np.empty(n)
            compiled.normal_fill(fast, 0.17, got)  # the kernel itself, whatever the size
            assert np.array_equal(want.view(np.int64), got.view(np.int64))
            # numpy's next draws follow on from the same state.
            assert ref.standard_normal() == fast.standard_normal()
        assert np.array_equal(ref.bit_generator.random_raw(8), fast.bit_generator.random_raw(8))
    tail = np.empty(2_000_000)
    kernels.normal_fill(np.random.default_rng(5), 1.0, tail)
    assert np.array_equal(tail, np.random.default_rng(5).normal(0.0, 1.0, tail.size))
    assert np.abs(tail).max() > 3.6541528853610088  # the ziggurat's tail was drawn from


def test_numpy_backend_normals_are_numpys(backend: None) -> None:
    kernels.set_backend("numpy")
    got = np.empty(1000)
    kernels.normal_fill(np.random.default_rng(2), 0.3, got)
    assert np.array_equal(got, np.random.default_rng(2).normal(0.0, 0.3, 1000))


@pytest.mark.parametrize(
    "wind",
    [WindParams(gust_amplitude=0.5), WindParams(turbulence_intensity=0.3, meander_amplitude_m_s=0.2)],
)
def test_compiled_retirement_count_is_numpys(wind: WindParams, backend: None) -> None:
    """``kernels.retire_count`` (the whole count compiled) retires exactly the puffs numpy's
    count does, at every check of a long run (puffs retire about once a second)."""
    kernels.set_backend("compiled")
    kernels.warm_up()
    assert_counts_agree(_field(wind, 4, 150.0, seed=11), 1200, every=5)
