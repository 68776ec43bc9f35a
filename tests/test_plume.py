"""Physics of the puff plume (Eq. 1-2) and agreement of the fast path with the brute force."""

import math

import numpy as np
import pytest

from plume_common.errors import ParameterError
from sim.plume import (
    PlumeParams,
    PuffField,
    fluctuation_hold_s,
    reference_concentration,
    reference_threshold,
)
from sim.wind import WindField, WindParams


def make(n_fields=1, seed=0, wind=None, duration=600.0, threshold=None, **plume):
    wp = wind or WindParams()
    rngs = [np.random.default_rng([seed, f]) for f in range(n_fields)]
    return PuffField(PlumeParams(**plume), WindField(wp, rngs, duration), threshold=threshold)


def reference_detect(field, xy, z_m=0.0):
    """Brute-force detection at (F, N, 2) query points: the exact sum against the threshold."""
    zz = np.broadcast_to(np.asarray(z_m, dtype=float), xy.shape[:2])
    return np.array(
        [
            [
                reference_concentration(field, f, xy[f, i], float(zz[f, i])) >= field.threshold
                for i in range(xy.shape[1])
            ]
            for f in range(xy.shape[0])
        ]
    )


def run(field, t_s, dt=0.05):
    for _ in range(int(round(t_s / dt))):
        field.step(dt)


@pytest.mark.parametrize("age", [0.5, 3.0, 12.0])
def test_puff_mass_is_conserved(age):
    # One puff (the next release is far in the future), integrated over a 3-D grid.
    f = make(release_period_s=1e6, emission_rate_per_s=2.5e-6, vertical_ratio=0.5, source_height_m=1.0)
    run(f, age)
    assert f.n_puffs == 1
    sh, sz = f.snapshot()["sigma_h_m"][0], f.snapshot()["sigma_z_m"][0]
    cx, cy = f.xy[0, 0]
    nh, nz = 61, 41
    gx = np.linspace(cx - 6 * sh, cx + 6 * sh, nh)
    gy = np.linspace(cy - 6 * sh, cy + 6 * sh, nh)
    gz = np.linspace(1.0 - 6 * sz, 1.0 + 6 * sz, nz)
    X, Y, Z = np.meshgrid(gx, gy, gz, indexing="ij")
    c = f.concentration(np.stack([X.ravel(), Y.ravel()], axis=1)[None], Z.ravel()[None])[0]
    dv = (gx[1] - gx[0]) * (gy[1] - gy[0]) * (gz[1] - gz[0])
    assert c.sum() * dv == pytest.approx(2.5, rel=1e-3)


@pytest.mark.parametrize("b", [1.0, 0.75])
def test_sigma_follows_growth_law(b):
    f = make(release_period_s=1e6, growth_exponent_h=b, growth_exponent_z=b)
    for age in (1.0, 4.0, 9.0):
        run(f, age - (f.t_s))
        snap = f.snapshot()
        assert snap["sigma_h_m"][0] == pytest.approx(f.a_h * age**b, rel=1e-9)
        # Measured second moment of the concentration along y equals sigma_h^2.
        cx, cy = f.xy[0, 0]
        s = snap["sigma_h_m"][0]
        y = np.linspace(cy - 8 * s, cy + 8 * s, 4001)
        pts = np.stack([np.full_like(y, cx), y], axis=1)[None]
        c = f.concentration(pts)[0]
        var = np.sum(c * (y - cy) ** 2) / np.sum(c)
        assert math.sqrt(var) == pytest.approx(s, rel=1e-3)


def test_spread_coefficient_tied_to_turbulence_intensity():
    for ti in (0.05, 0.3):
        f = make(wind=WindParams(turbulence_intensity=ti, mean_speed_m_s=2.0), spread_coeff=0.1)
        assert f.a_h == pytest.approx(0.1 * ti * 2.0)


@pytest.mark.parametrize("advection, dt", [("per_step", 0.05), ("per_step", 0.2), ("held", 0.05)])
def test_puff_centres_drift_at_mean_wind(advection, dt):
    # Eq. (2): centres move at the mean wind and random-walk with the fluctuations, which
    # are new every step (per_step, the default) or held for advection_step_s (held).
    ti, t = 0.2, 20.0
    f = make(
        n_fields=400,
        release_period_s=1e6,
        wind=WindParams(turbulence_intensity=ti),
        advection=advection,
        advection_step_s=1.0,
    )
    run(f, t, dt)
    x, y = f.xy[:, 0, 0], f.xy[:, 0, 1]
    tau = dt if advection == "per_step" else 1.0
    spread = ti * 1.0 * math.sqrt(tau * t)
    se = spread / math.sqrt(400)
    assert x.mean() == pytest.approx(1.0 * t, abs=4 * se)
    assert y.mean() == pytest.approx(0.0, abs=4 * se)
    assert y.std() == pytest.approx(spread, rel=0.15)


def test_default_advection_is_per_step_and_puffs_share_it_with_fliers():
    p = PlumeParams()
    assert p.advection.value == "per_step" and fluctuation_hold_s(p) is None
    assert fluctuation_hold_s(PlumeParams(advection="held", advection_step_s=0.7)) == 0.7


def test_held_centre_spread_independent_of_simulation_step():
    # With the held alternative the increment is a decorrelation time: refining dt keeps
    # the statistics.
    stds = []
    for dt in (0.05, 0.25):
        f = make(
            n_fields=400,
            seed=3,
            release_period_s=1e6,
            wind=WindParams(turbulence_intensity=0.2),
            advection="held",
        )
        run(f, 10.0, dt)
        stds.append(f.xy[:, 0, 1].std())
    assert stds[0] == pytest.approx(stds[1], rel=0.15)


def test_release_period_keeps_the_emission_rate():
    # m = q T: the mass released per second, and the threshold, do not depend on T.
    for T in (0.05, 0.25, 1.0):
        p = PlumeParams(release_period_s=T, emission_rate_per_s=2.0)
        assert p.puff_mass == pytest.approx(2.0 * T)
        assert reference_threshold(p) == pytest.approx(2.0 / (2 * math.pi) ** 1.5, rel=1e-15)
        f = make(release_period_s=T, emission_rate_per_s=2.0)
        run(f, 3.0)
        assert f.n_puffs * p.puff_mass == pytest.approx(2.0 * (3.0 + T), rel=1e-9)


def test_fast_path_matches_brute_force_on_seeded_fields():
    f = make(
        n_fields=3,
        seed=11,
        wind=WindParams(turbulence_intensity=0.15, gust_amplitude=0.3, meander_amplitude_m_s=0.2),
    )
    run(f, 40.0)
    rng = np.random.default_rng(5)
    pts = np.stack([rng.uniform(-1, 35, (3, 300)), rng.uniform(-2, 2, (3, 300))], axis=2)
    z = rng.uniform(-0.5, 0.5, (3, 300))
    fast = f.concentration(pts, z)
    ref = np.array(
        [[reference_concentration(f, i, pts[i, j], z[i, j]) for j in range(300)] for i in range(3)]
    )
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-300)
    det = fast >= f.threshold
    np.testing.assert_array_equal(det, reference_detect(f, pts, z))
    assert det.any() and not det.all()  # the sample straddles the threshold


def test_concentration_at_threshold_is_the_exact_sum():
    # Points placed where C equals the threshold to rounding: both fast paths return the
    # exact sum there, so comparing with the threshold gives the reference's answer.
    f = make(release_period_s=1e6, emission_rate_per_s=1e-6, threshold=1 / (2 * math.pi) ** 1.5)
    run(f, 5.0)
    cx, cy = f.xy[0, 0]
    sh = f.snapshot()["sigma_h_m"][0]
    peak = f.concentration(np.array([[[cx, cy]]]))[0, 0]
    r = sh * math.sqrt(2 * math.log(peak / f.threshold))
    n_near = 0
    for dr in np.linspace(-5e-11, 5e-11, 41) * r:
        p = np.array([[[cx, cy + r + dr]]])
        exact = reference_concentration(f, 0, p[0, 0], 0.0)
        grid = f.concentration(p)[0, 0]
        points = f.concentration_points(np.zeros(1, int), p[0])[0]
        if abs(exact - f.threshold) <= 1e-9 * f.threshold:
            n_near += 1
            assert grid == exact and points == exact
        assert (grid >= f.threshold) == (points >= f.threshold) == (exact >= f.threshold)
    assert n_near > 30


class ArchivingField(PuffField):
    """Keeps every retired puff, advected like a live one (same mean wind, independent
    fluctuations of the same rms), so the brute force can sum all puffs ever released."""

    def __init__(self, *a, **kw):
        self.arch_xy = None
        self.arch_t = np.empty(0)
        self._arch_rng = np.random.default_rng(123)
        super().__init__(*a, **kw)
        self.arch_xy = np.empty((self.n_fields, 0, 2))

    def _drop_oldest(self, k):
        if k > 0:
            self.arch_xy = np.concatenate([self.arch_xy, self.xy[:, :k]], axis=1)
            self.arch_t = np.concatenate([self.arch_t, self.release_t_s[:k]])
        super()._drop_oldest(k)

    def step(self, dt_s):
        if self.arch_t.size:
            rms = self.wind.params.fluctuation_rms_m_s
            fl = self._arch_rng.normal(0.0, rms, self.arch_xy.shape)
            self.arch_xy = self.arch_xy + (self.wind.mean(self.t_s)[:, None, :] + fl) * dt_s
        super().step(dt_s)

    def brute_force(self, f, pts):
        """Exact-enough sum over live and retired puffs at (N, 2) points of field f."""
        t_rel = np.concatenate([self.arch_t, self.release_t_s])
        cxy = np.concatenate([self.arch_xy[f], self.xy[f]])
        age = np.maximum(self.t_s - t_rel, 1e-9)
        sh, sz = self.a_h * age, self.a_z * age
        amp = self.params.puff_mass / ((2 * math.pi) ** 1.5 * sh * sh * sz)
        d2 = ((pts[:, None, :] - cxy[None]) ** 2).sum(axis=2)
        terms = amp * np.exp(-d2 / (2 * sh * sh))
        c = terms.sum(axis=1)
        for i in np.nonzero(np.abs(c - self.threshold) <= 1e-6 * self.threshold)[0]:
            c[i] = math.fsum(terms[i])
        return c


def test_retirement_never_changes_a_detection_of_dense_overlapping_puffs():
    # T = 0.05 s at the default emission rate, TI 0.3: a puff's own peak drops below C*
    # after max_age_s (~12 s, 12 m), but overlapping puffs keep the plume detectable several
    # times farther. Detections with retirement must equal the sum over every puff ever
    # released (retirement starts after ~2 minutes here), and the plume must not be cut
    # where single puffs fade.
    wind = WindField(
        WindParams(turbulence_intensity=0.3, meander_amplitude_m_s=0.2),
        [np.random.default_rng([21, f]) for f in range(2)],
        200.0,
    )
    f = ArchivingField(PlumeParams(release_period_s=0.05), wind)
    rng = np.random.default_rng(8)
    cut_m = 1.0 * f.max_age_s
    n_det = n_far = 0
    for k in range(int(150 / 0.05)):
        f.step(0.05)
        if k % 50 or f.t_s < 10:
            continue
        for fi in range(2):
            pts = np.stack([rng.uniform(0, 150, 500), rng.uniform(-4, 4, 500)], axis=1)
            fast = f.concentration_points(np.full(500, fi), pts) >= f.threshold
            ref = f.brute_force(fi, pts) >= f.threshold
            np.testing.assert_array_equal(fast, ref)
            n_det += int(ref.sum())
            n_far += int((ref & (pts[:, 0] > 2 * cut_m)).sum())
    assert f.n_retired > 300  # retirement did happen
    assert n_det > 300 and n_far > 100  # detected well beyond where single puffs fade


def test_retirement_bounds_memory():
    f = make(wind=WindParams(turbulence_intensity=0.3))
    counts = []
    for _ in range(int(400 / 0.1)):
        f.step(0.1)
        counts.append(f.n_puffs)
    # A steady state: the oldest puffs go as fast as new ones come.
    assert f.n_retired > 200
    assert max(counts[-1000:]) <= 1.25 * min(counts[-1000:])


def test_reference_threshold_is_the_peak_of_one_seconds_puff():
    # C* = q 1 s / ((2 pi)^1.5 * 1 m^3): a puff of one second's emission with sigma_h =
    # sigma_z = 1 m has this peak.
    for q in (1.0, 2.5):
        p = PlumeParams(emission_rate_per_s=q)
        assert reference_threshold(p) == pytest.approx(q / (2 * math.pi) ** 1.5, rel=1e-15)
    f = make()
    assert f.threshold == reference_threshold(f.params)


def test_threshold_given_to_the_field_sets_retirement():
    # A lower detection level keeps puffs (detectable, so alive) for longer.
    lo, hi = (
        make(threshold=0.01, wind=WindParams(turbulence_intensity=0.3)),
        make(threshold=0.1, wind=WindParams(turbulence_intensity=0.3)),
    )
    assert lo.max_age_s > hi.max_age_s
    for f in (lo, hi):
        run(f, 200.0, 0.1)
    assert hi.n_retired > 0 and lo.n_puffs > hi.n_puffs


@pytest.mark.parametrize("thr", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_threshold_named(thr):
    with pytest.raises(ParameterError) as e:
        make(threshold=thr)
    assert e.value.parameter == "threshold"


def test_concentration_points_agree_with_the_grid_at_the_threshold():
    f = make(n_fields=2, seed=2)
    run(f, 30.0)
    pts = np.stack(np.meshgrid(np.linspace(0, 30, 40), np.linspace(-1.5, 1.5, 20)), -1).reshape(1, -1, 2)
    pts = np.repeat(pts, 2, axis=0)
    grid = f.concentration(pts)
    points = f.concentration_points(np.repeat([0, 1], pts.shape[1]), pts.reshape(-1, 2)).reshape(2, -1)
    np.testing.assert_array_equal(points >= f.threshold, grid >= f.threshold)
    np.testing.assert_allclose(points, grid, rtol=1e-9, atol=1e-3 * 1e-9 * f.threshold)
    assert (grid >= f.threshold).any() and not (grid >= f.threshold).all()


def test_same_seed_same_plume():
    a, b = make(n_fields=2, seed=9), make(n_fields=2, seed=9)
    run(a, 15.0)
    run(b, 15.0)
    np.testing.assert_array_equal(a.xy, b.xy)
    c = make(n_fields=2, seed=10)
    run(c, 15.0)
    assert not np.array_equal(a.xy, c.xy)


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"growth_exponent_h": 0.0}, "growth_exponent_h"),
        ({"growth_exponent_z": -1.0}, "growth_exponent_z"),
        ({"release_period_s": 0}, "release_period_s"),
        ({"spread_coeff": 0}, "spread_coeff"),
    ],
)
def test_bad_plume_parameters_named(kw, name):
    with pytest.raises(ParameterError) as e:
        PlumeParams(**kw)
    assert e.value.parameter == name


def test_zero_turbulence_refused_by_plume():
    with pytest.raises(ParameterError) as e:
        make(wind=WindParams(turbulence_intensity=0.0))
    assert e.value.parameter == "turbulence_intensity"
