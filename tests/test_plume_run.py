"""``PuffField.run`` (many steps compiled) against the same number of ``PuffField.step`` calls."""

from __future__ import annotations

import numpy as np
import pytest

from sim import kernels
from sim.plume import PlumeParams, PuffField
from sim.wind import WindField, WindParams

DT_S = 0.05


def _pair(wind: WindParams, plume: PlumeParams, seed: int) -> tuple[PuffField, PuffField]:
    def one() -> PuffField:
        w = WindField(wind, [np.random.default_rng(seed + i) for i in range(3)], 400.0)
        return PuffField(plume, w)

    return one(), one()


def _same_state(a: PuffField, b: PuffField) -> None:
    assert a.t_s == b.t_s
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.release_t_s, b.release_t_s)
    assert (a.n_retired, a._next_release, a._next_retire_s) == (
        b.n_retired,
        b._next_release,
        b._next_retire_s,
    )
    for ra, rb in zip(a.wind.rngs, b.wind.rngs, strict=True):
        assert ra.bit_generator.state == rb.bit_generator.state


@pytest.mark.parametrize(
    ("wind", "plume"),
    [
        (WindParams(meander_amplitude_m_s=0.1, gust_amplitude=0.4), PlumeParams()),
        (WindParams(turbulence_intensity=0.3, meander_amplitude_m_s=0.2), PlumeParams()),
        # Dense, overlapping puffs: many live, retirement decided on close bounds.
        (WindParams(turbulence_intensity=0.1, gust_amplitude=0.5), PlumeParams(release_period_s=0.2)),
    ],
)
def test_run_is_the_steps_bit_for_bit(wind: WindParams, plume: PlumeParams, compiled: None) -> None:
    """Positions, releases, retirements at the same steps, the generators' state, and the
    views taken before the sampled steps: all equal to stepping one step at a time."""
    a, b = _pair(wind, plume, seed=7)
    n, samples = 6000, range(900, 6000, 7)
    want = []
    for k in range(n):
        if k in samples:
            want.append(a.frozen_view())
        a.step(DT_S)
    got = b.run(DT_S, n, samples)
    _same_state(a, b)
    assert a.n_retired > 0  # retirement was exercised
    assert len(got) == len(want) == len(samples)
    for va, vb in zip(want, got, strict=True):
        assert va.t_s == vb.t_s
        assert np.array_equal(va.xy, vb.xy) and np.array_equal(va.release_t_s, vb.release_t_s)
    # The field steps on as if it had been stepped all along.
    for _ in range(30):
        a.step(DT_S)
        b.step(DT_S)
    _same_state(a, b)


def test_run_resumes_and_numpy_backend_steps(compiled: None) -> None:
    """Runs in pieces equal one run; the numpy backend's run is plain stepping."""
    wind = WindParams(meander_amplitude_m_s=0.2, gust_amplitude=0.3)
    a, b = _pair(wind, PlumeParams(), seed=3)
    a.run(DT_S, 2500)
    b.run(DT_S, 1000)
    b.run(DT_S, 1500)
    _same_state(a, b)
    kernels.set_backend("numpy")
    c, d = _pair(wind, PlumeParams(), seed=3)
    views = c.run(DT_S, 2500, range(0, 2500, 500))
    kernels.set_backend("compiled")
    d.run(DT_S, 2500)
    _same_state(a, c)
    _same_state(c, d)
    assert len(views) == 5 and views[0].t_s == 0.0 and views[1].n_puffs > 1


def test_run_leaves_close_calls_to_numpy(compiled: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """A count the compiled loop does not settle (here: every count, with a band that makes
    each amplitude test a close call) returns to numpy's count, at the same step."""
    from sim import retire

    wind = WindParams(turbulence_intensity=0.3, meander_amplitude_m_s=0.2)
    a, b = _pair(wind, PlumeParams(), seed=5)
    for _ in range(3000):
        a.step(DT_S)
    monkeypatch.setattr(retire, "CLOSE_CALL", 1.0)
    b.run(DT_S, 3000)
    _same_state(a, b)
    assert a.n_retired > 0
