"""The virtual-plume measurement (sim.stats) on a synthetic field of known mean, and on
the puff plume."""

import math

import numpy as np
import pytest

from plume_common.errors import ParameterError
from sim.plume import PlumeParams, PuffField, reference_threshold
from sim.stats import isoline_extent, measure_virtual_plume
from sim.wind import WindField, WindParams

THR = 1.0


def amp(x):
    return 40.0 * np.exp(-np.asarray(x) / 3.0)


def sig(x):
    return 0.1 + 0.02 * np.asarray(x)


D, C0 = 0.2, 0.1


class Synthetic:
    """Two realisations of an intermittent, wandering field whose long-time mean is known:
    at step k field f is 4 A(x) g(y - C0 - s d) on two steps of four (s = (-1)^(k+f)),
    and zero otherwise, so the mean is A(x) [g(y - C0 - d) + g(y - C0 + d)]."""

    n_fields = 2

    def __init__(self):
        self.k = 0

    def step(self, dt_s):
        self.k += 1

    def concentration(self, xy, z_m=0.0):
        x, y = xy[..., 0], xy[..., 1]
        on = (self.k % 4) < 2
        s = np.array([(-1) ** (self.k + f) for f in range(2)])[:, None]
        g = np.exp(-((y - C0 - s * D) ** 2) / (2 * sig(x) ** 2))
        return 4 * amp(x) * g * on


def true_mean(x, y):
    g = lambda off: np.exp(-((y - C0 - off) ** 2) / (2 * sig(x) ** 2))  # noqa: E731
    return amp(x) * (g(D) + g(-D))


def true_extent(x):
    """Outermost roots of true_mean = THR by bisection, or None."""
    if true_mean(x, C0 + D) < THR and true_mean(x, C0) < THR:
        return None

    def root(inside, outside):
        for _ in range(200):
            mid = 0.5 * (inside + outside)
            if true_mean(x, mid) >= THR:
                inside = mid
            else:
                outside = mid
        return inside

    return root(C0 - D, C0 - 10), root(C0 + D, C0 + 10)


def test_synthetic_field_of_known_width():
    xs = np.arange(6.0, 21.0, 1.0)
    vp = measure_virtual_plume(
        Synthetic(), threshold=THR, duration_s=4.0, dt_s=0.05, spin_up_s=0.2, x_m=xs, sample_every_s=0.05
    )
    assert vp.samples == 80 * 2
    for i, x in enumerate(xs):
        ext = true_extent(x)
        np.testing.assert_allclose(vp.mean_concentration[i], true_mean(x, vp.y_m), rtol=1e-12)
        if ext is None:
            assert math.isnan(vp.y_low_m[i]) and vp.half_width_m[i] == 0 and vp.width_m[i] == 0
        else:
            lo, hi = ext
            assert vp.y_low_m[i] == pytest.approx(lo, abs=2e-3)
            assert vp.y_high_m[i] == pytest.approx(hi, abs=2e-3)
            assert vp.half_width_m[i] == pytest.approx(max(abs(lo), abs(hi)), abs=2e-3)
    # The field's width shrinks downstream here and vanishes far away.
    assert vp.half_width_m[0] > 0.3 and vp.half_width_m[-1] == 0
    assert not vp.truncated.any()
    s = vp.summary()
    assert s["max_half_width_m"] == pytest.approx(vp.half_width_m.max())
    assert vp.half_width_at(6.5) == pytest.approx(0.5 * (vp.half_width_m[0] + vp.half_width_m[1]))


def test_isoline_extent_edges_and_gaussian_exactness():
    y = np.linspace(-1, 1, 41)
    c = 10 * np.exp(-(y**2) / (2 * 0.2**2))
    lo, hi, trunc = isoline_extent(y, c, 1.0)
    # Log-linear interpolation on a Gaussian tail: second order in the grid step.
    want = 0.2 * math.sqrt(2 * math.log(10))
    assert hi == pytest.approx(want, abs=1e-3) and lo == pytest.approx(-want, abs=1e-3)
    assert not trunc
    assert isoline_extent(y, np.full_like(y, 2.0), 1.0) == (-1.0, 1.0, True)
    lo, hi, trunc = isoline_extent(y, np.zeros_like(y), 1.0)
    assert math.isnan(lo) and math.isnan(hi) and not trunc


def test_bad_arguments_named():
    with pytest.raises(ParameterError, match="duration_s"):
        measure_virtual_plume(Synthetic(), threshold=THR, duration_s=0, dt_s=0.05, spin_up_s=0)
    with pytest.raises(ParameterError, match="sample_every_s"):
        measure_virtual_plume(
            Synthetic(), threshold=THR, duration_s=1, dt_s=0.05, spin_up_s=0, sample_every_s=0.01
        )


def test_puff_plume_virtual_width_grows_with_turbulence():
    # The paper: "the low level of turbulence generates ... a smaller width of the long
    # time averaged concentration ("virtual plume") as compared to higher turbulence".
    widths = {}
    for ti in (0.05, 0.3):
        rngs = [np.random.default_rng([1, f]) for f in range(2)]
        wind = WindField(WindParams(turbulence_intensity=ti), rngs, 200.0)
        vp = measure_virtual_plume(
            PuffField(PlumeParams(), wind),
            threshold=reference_threshold(PlumeParams()),
            duration_s=60.0,
            dt_s=0.05,
            spin_up_s=25.0,
            x_m=np.array([6.0, 13.0, 20.0]),
            y_m=np.arange(-4, 4.001, 0.05),
            sample_every_s=0.25,
        )
        assert not vp.truncated.any()
        assert np.all(vp.half_width_m > 0)
        widths[ti] = vp.half_width_m
    assert np.all(widths[0.3] > widths[0.05])
