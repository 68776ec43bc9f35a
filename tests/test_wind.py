"""Physics of the wind model: fluctuation rms, gusts, meandering, seeding."""

import numpy as np
import pytest

from plume_common.errors import ParameterError
from sim.wind import PointWind, WindField, WindParams


def _field(n=1, seed=0, duration=600.0, **kw):
    rngs = [np.random.default_rng([seed, f]) for f in range(n)]
    return WindField(WindParams(**kw), rngs, duration)


@pytest.mark.parametrize("ti", [0.05, 0.15, 0.3])
def test_fluctuation_rms_equals_ti_times_u(ti):
    w = _field(turbulence_intensity=ti, mean_speed_m_s=2.0)
    xy = np.zeros((1, 200_000, 2))
    v = w.velocity(0.0, xy)[0]
    fl = v - np.array([2.0, 0.0])
    rms = np.sqrt((fl**2).mean(axis=0))
    # Standard error of an rms estimate from 2e5 samples is ~0.16 %.
    np.testing.assert_allclose(rms, [ti * 2.0, ti * 2.0], rtol=0.01)
    np.testing.assert_allclose(fl.mean(axis=0), [0, 0], atol=5 * ti * 2.0 / np.sqrt(2e5))


def test_fluctuations_uncorrelated_in_space_and_time():
    w = _field(turbulence_intensity=0.2)
    xy = np.zeros((1, 50_000, 2))
    a = w.velocity(0.0, xy)[0] - [1, 0]
    b = w.velocity(0.0, xy)[0] - [1, 0]  # same points, same time: new draws
    # neighbouring points in one call
    corr_space = np.corrcoef(a[:-1, 0], a[1:, 0])[0, 1]
    corr_time = np.corrcoef(a[:, 0], b[:, 0])[0, 1]
    corr_uv = np.corrcoef(a[:, 0], a[:, 1])[0, 1]
    for c in (corr_space, corr_time, corr_uv):
        assert abs(c) < 0.02


def test_gusts_within_bounds():
    amp, lo, hi = 0.5, 10.0, 30.0
    w = _field(
        n=50,
        gust_amplitude=amp,
        gust_count=3,
        gust_hold_min_s=lo,
        gust_hold_max_s=hi,
        turbulence_intensity=0.0,
    )
    assert np.all(np.abs(w.gust_amplitude_m_s) <= amp * 1.0)
    assert np.all((w.gust_hold_s >= lo) & (w.gust_hold_s <= hi))
    assert np.all((w.gust_start_s >= 0) & (w.gust_start_s <= 600))
    t = np.arange(0, 700, 0.5)
    ug = np.array([w.gust(ti) for ti in t])  # (T, F)
    assert np.all(np.abs(ug) <= amp + 1e-12)
    # Each field's gust signal is piecewise constant: steps only at gust starts/ends.
    for f in range(5):
        edges = np.sort(np.concatenate([w.gust_start_s[f], w.gust_start_s[f] + w.gust_hold_s[f]]))
        changes = t[1:][np.diff(ug[:, f]) != 0]
        for c in changes:
            assert np.min(np.abs(edges - c)) <= 0.5 + 1e-9
        # Outside every gust window, U_g is zero.
        inside = np.zeros_like(t, dtype=bool)
        for s, h in zip(w.gust_start_s[f], w.gust_hold_s[f], strict=True):
            inside |= (t >= s) & (t < s + h)
        assert np.all(ug[~inside, f] == 0)
    # Mean streamwise wind is U + U_g.
    np.testing.assert_allclose(w.mean(123.0)[:, 0], 1.0 + w.gust(123.0))


def test_gusts_present_and_spread():
    w = _field(n=200, gust_amplitude=0.5, gust_count=3)
    a = w.gust_amplitude_m_s.ravel()
    # Uniform in [-0.5, 0.5]: both signs, spread over the range.
    assert a.min() < -0.4 and a.max() > 0.4


def test_meander_period_and_amplitude():
    w = _field(meander_amplitude_m_s=0.3, meander_period_s=120.0, turbulence_intensity=0.0)
    t = np.arange(0, 1200, 0.5)
    vm = np.array([w.meander(ti)[0] for ti in t])
    np.testing.assert_allclose(vm.max(), 0.3, rtol=1e-3)
    np.testing.assert_allclose(vm.min(), -0.3, rtol=1e-3)
    spec = np.abs(np.fft.rfft(vm))
    freqs = np.fft.rfftfreq(t.size, 0.5)
    assert freqs[np.argmax(spec)] == pytest.approx(1 / 120.0, rel=1e-6)
    np.testing.assert_allclose(w.meander(17.0), w.meander(17.0 + 120.0), atol=1e-12)
    # Same everywhere: the mean part does not depend on position.
    assert w.mean(5.0).shape == (1, 2)


def test_same_seed_same_numbers_and_fields_independent_of_batch():
    a = _field(n=3, seed=7, turbulence_intensity=0.1, gust_amplitude=0.3)
    b = _field(n=3, seed=7, turbulence_intensity=0.1, gust_amplitude=0.3)
    xy = np.zeros((3, 10, 2))
    np.testing.assert_array_equal(a.velocity(1.0, xy), b.velocity(1.0, xy))
    # Field 1 alone with its own generator gives the same numbers as inside the batch.
    alone = WindField(a.params, [np.random.default_rng([7, 1])], 600.0)
    c = _field(n=3, seed=7, turbulence_intensity=0.1, gust_amplitude=0.3)
    np.testing.assert_array_equal(alone.velocity(1.0, np.zeros((1, 10, 2)))[0], c.velocity(1.0, xy)[1])


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"turbulence_intensity": -0.1}, "turbulence_intensity"),
        ({"mean_speed_m_s": -1}, "mean_speed_m_s"),
        ({"gust_amplitude": 1.5}, "gust_amplitude"),
        ({"gust_count": -1}, "gust_count"),
        ({"gust_hold_min_s": 40, "gust_hold_max_s": 30}, "gust_hold_min_s"),
        ({"meander_period_s": 0}, "meander_period_s"),
    ],
)
def test_bad_parameters_named(kw, name):
    with pytest.raises(ParameterError) as e:
        WindParams(**kw)
    assert e.value.parameter == name
    assert name in str(e.value)


def test_velocity_shape_checked():
    w = _field()
    with pytest.raises(ValueError, match="shape"):
        w.velocity(0.0, np.zeros((2, 3, 2)))


# -- fluctuation model seen by moving points ---------------------------------------------------


def test_point_wind_per_step_draws_anew_every_step():
    w = _field(n=2, turbulence_intensity=0.2)
    pw = PointWind(w, 20_000)
    a = pw.velocity(0.0) - [1.0, 0.0]
    b = pw.velocity(0.05) - [1.0, 0.0]
    assert a.shape == (2, 20_000, 2)
    np.testing.assert_allclose(np.sqrt((a**2).mean(axis=(0, 1))), [0.2, 0.2], rtol=0.02)
    assert abs(np.corrcoef(a[..., 0].ravel(), b[..., 0].ravel())[0, 1]) < 0.03


def test_point_wind_held_keeps_samples_until_the_next_instant():
    w = _field(turbulence_intensity=0.2)
    pw = PointWind(w, 1000, hold_s=1.0)
    dt = 0.05
    f = [pw.fluctuation(k * dt).copy() for k in range(int(round(2.5 / dt)))]
    # Constant over [0, 1), [1, 2), [2, ...); new at 1 s and 2 s.
    for k in range(1, 20):
        np.testing.assert_array_equal(f[k], f[0])
    assert np.all(f[20] != f[19])
    for k in range(21, 40):
        np.testing.assert_array_equal(f[k], f[20])
    assert np.all(f[40] != f[39])
    # Points added between instants draw at once, and are redrawn with the rest.
    pw.add(5)
    g = pw.fluctuation(2.5)
    assert g.shape == (1, 1005, 2)
    np.testing.assert_array_equal(g[:, :1000], f[40])
    assert np.all(g[:, 1000:] != 0)
    pw.keep(slice(3, None))
    assert pw.n == 1002
    np.testing.assert_array_equal(pw.fluctuation(2.6)[:, :997], f[40][:, 3:])


@pytest.mark.parametrize("hold_s", [None, 0.5, 1.0])
def test_wander_of_advected_points_follows_the_hold_time(hold_s):
    # Eq. (2) with white fluctuations held for tau (tau = dt per step): a point's transverse
    # position after t has variance (TI U)^2 tau t (t >> tau): the hold sets the wander.
    ti, dt, t_end = 0.2, 0.05, 10.0
    w = _field(n=2, seed=5, turbulence_intensity=ti)
    pw = PointWind(w, 4000, hold_s=hold_s)
    y = np.zeros((2, 4000))
    n_steps = int(round(t_end / dt))
    for k in range(n_steps):
        y += pw.velocity(k * dt)[..., 1] * dt
    tau = dt if hold_s is None else hold_s
    want = (ti * 1.0) ** 2 * tau * t_end
    # Standard error of a variance from 8000 Gaussian samples: ~1.6 %.
    assert y.var() == pytest.approx(want, rel=0.08)


def test_bad_hold_named():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError) as e:
            PointWind(_field(), 3, hold_s=bad)
        assert e.value.parameter == "hold_s"
