"""The compiled twin of infotaxis's belief update and decision (plume_pilot._infotaxis_kernel)
against the numpy reference (plume_pilot.infotaxis) on seeded inputs: the same beliefs and
entropy terms within float tolerance, the same decisions and the same flights."""

from __future__ import annotations

import numpy as np
import pytest

from plume_pilot.infotaxis import InfotaxisNavigator, make_navigator
from plume_pilot.infotaxis_model import EncounterModel, InfotaxisParams
from plume_pilot.navigation import NavigatorParams, Strategy

# Stated tolerances: ln b after the factors, and Delta S (sums left to right vs pairwise;
# cells below 1e-30 of belief left out of the kernel's sums). ln b also to 1e-12 absolute,
# which is b to 1e-12 relative: a cell near ln b = 0 is a difference of terms of order 1-100,
# whose last bits move with the SIMD loops numpy picks for the machine: on an AVX-512 CPU
# (numpy's X86_V4) one cell in 115,200 was 3.5e-14 apart, 2.8e-12 relative, after 1,200
# steps; with NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" it met rtol 1e-12 alone.
_LOG_B_RTOL = 1e-12
_LOG_B_ATOL = 1e-12
_DS_ATOL = 1e-11


def _pair(n: int, seed: int, params: NavigatorParams | None = None) -> tuple[InfotaxisNavigator, ...]:
    """A numpy and a compiled navigator in the same random mid-search state."""
    params = params or NavigatorParams(strategy=Strategy.INFOTAXIS)
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**63, size=n, dtype=np.uint64)
    ref, fast = make_navigator(params, seeds), make_navigator(params, seeds, compiled=True)
    ip = params.infotaxis
    ang = rng.uniform(-np.pi, np.pi, n)
    state = {
        "axis": np.stack([np.cos(ang), np.sin(ang)], 1),
        "origin": rng.normal(0.0, 3.0, (n, 2)),
        "wind_speed": rng.uniform(0.3, 2.0, n),
        "leg_clean_s": np.where(rng.random(n) < 0.8, rng.uniform(0.05, 1.5, n), 0.0),
        # Broad and sharp beliefs (the latter: most cells far below the maximum).
        "log_b": rng.normal(0.0, 1.0, (n, ref.cell_u.size)) * rng.choice([1.0, 30.0, 800.0], (n, 1)),
    }
    # Positions in the belief's frame: anywhere on the grid, some on a cell's centre.
    u = rng.uniform(-ip.grid_upwind_m, ip.grid_downwind_m, n)
    w = rng.uniform(-ip.grid_half_width_m, ip.grid_half_width_m, n)
    u[:5] = ref.cell_u[:5] + 0.3
    ax, perp = state["axis"], np.stack([-state["axis"][:, 1], state["axis"][:, 0]], 1)
    state["pos"] = state["origin"] + u[:, None] * ax + w[:, None] * perp
    state["leg_start"] = state["pos"] - 0.3 * ax * rng.choice([-1.0, 1.0], (n, 1))
    for nav in (ref, fast):
        for k, v in state.items():
            setattr(nav, k, v.copy())
    return ref, fast


def test_no_detection_factors_match_the_reference() -> None:
    ref, fast = _pair(200, 1)
    idx = np.arange(0, 200, 2)
    ref._flush_clean(idx)
    fast._flush_clean(idx)
    np.testing.assert_allclose(fast.log_b, ref.log_b, rtol=_LOG_B_RTOL, atol=_LOG_B_ATOL)
    assert np.array_equal(fast.leg_start, ref.leg_start) and np.array_equal(fast.leg_clean_s, ref.leg_clean_s)


@pytest.mark.parametrize("dt_s", [0.05, 1.0, 1e-9])
def test_detection_factors_match_the_reference(dt_s: float) -> None:
    ref, fast = _pair(200, 2)
    idx = np.arange(1, 200, 3)
    ref._hit(idx, dt_s)
    fast._hit(idx, dt_s)
    np.testing.assert_allclose(fast.log_b, ref.log_b, rtol=_LOG_B_RTOL, atol=_LOG_B_ATOL)


@pytest.mark.parametrize(
    "params",
    [
        NavigatorParams(strategy=Strategy.INFOTAXIS),
        # Another grid, interval and model: nothing in the kernel is tied to the defaults.
        NavigatorParams(
            strategy=Strategy.INFOTAXIS,
            ground_speed_m_s=0.5,
            infotaxis=InfotaxisParams(
                grid_upwind_m=12.0,
                grid_downwind_m=3.0,
                grid_half_width_m=3.0,
                cell_m=0.25,
                decision_interval_s=0.4,
                model=EncounterModel(diffusivity_m2_s=0.05, lifetime_s=20.0, amplitude_hz=3.0, sensor_m=0.05),
            ),
        ),
    ],
)
def test_entropy_terms_and_decisions_match_the_reference(params: NavigatorParams) -> None:
    ref, fast = _pair(300, 3, params)
    idx = np.arange(300)
    d_ref = ref.expected_entropy_change(idx)
    d_fast = fast.expected_entropy_change(idx)
    np.testing.assert_allclose(fast.log_b, ref.log_b, rtol=_LOG_B_RTOL, atol=_LOG_B_ATOL)
    np.testing.assert_allclose(d_fast, d_ref, rtol=0, atol=_DS_ATOL)
    # The same move wherever the best is ahead of the second by more than the tolerance.
    srt = np.sort(d_ref, axis=1)
    clear = srt[:, 1] - srt[:, 0] > 10 * _DS_ATOL
    assert clear.mean() > 0.5
    assert np.array_equal(d_fast.argmin(1)[clear], d_ref.argmin(1)[clear])


def test_the_same_flights_from_the_same_detections() -> None:
    """Both navigators from the same detections and wind, 1,200 steps (60 s): the same
    velocities every step and the same counters."""
    n, steps = 120, 1200
    rng = np.random.default_rng(4)
    seeds = rng.integers(0, 2**63, size=n, dtype=np.uint64)
    params = NavigatorParams(strategy=Strategy.INFOTAXIS)
    ref, fast = make_navigator(params, seeds), make_navigator(params, seeds, compiled=True)
    # Onsets at 0.2-2 Hz per flier, first detections spread over the first 10 s.
    rate = rng.uniform(0.01, 0.1, n)
    hits = rng.random((steps, n)) < rate
    wind = np.stack([1.0 + 0.3 * rng.standard_normal((steps, n)), 0.3 * rng.standard_normal((steps, n))], 2)
    for k in range(steps):
        a = ref.step(k * 0.05, hits[k], wind[k]).velocity_m_s
        b = fast.step(k * 0.05, hits[k], wind[k]).velocity_m_s
        assert np.array_equal(a, b), f"step {k}"
    for key, v in ref.counters().items():
        assert np.array_equal(fast.counters()[key], v), key
    np.testing.assert_allclose(fast.log_b, ref.log_b, rtol=_LOG_B_RTOL, atol=_LOG_B_ATOL)


def test_the_runner_flies_the_compiled_twin_and_the_same_twins() -> None:
    """An infotaxis batch as the runner flies it (compiled belief and decision, the twins in
    the fused loop) against the numpy reference of both: the same rows."""
    from plume_pilot.experiment import batch
    from plume_pilot.experiment.spec import ExperimentSpec, StartRegion, make_batches, resolve_groups
    from sim import kernels

    spec = ExperimentSpec(
        sweep={"wind.turbulence_intensity": [0.15]},
        fixed={"navigator.strategy": "infotaxis"},
        n_fields=1,
        fliers_per_field=12,
        time_limit_s=40.0,
        sample_paths=0,
    )
    group = resolve_groups(spec, "t.yaml")[0]
    b = make_batches(spec, [group])[0]
    fast = batch.run_batch(spec, group, b, spec.seed)["rows"]
    fixed = StartRegion(y_half_width_m=0.3)
    assert batch.build_fields(group.world, group.navigator, 1, 0, (0,), 2, fixed, 1.0).navigator.compiled
    was = kernels.backend()
    try:
        kernels.set_backend("numpy")
        ref = batch.run_batch(spec, group, b, spec.seed)["rows"]
    finally:
        kernels.set_backend(was)
    assert sum(r["started"] for r in ref) >= 6
    assert len(fast) == len(ref) == 24
    for a, b_ in zip(fast, ref, strict=True):
        assert a.keys() == b_.keys()
        for k, v in a.items():
            assert v == b_[k] or (v != v and b_[k] != b_[k]), (k, v, b_[k])
