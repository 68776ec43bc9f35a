"""Infotaxis: the K0 approximation, the encounter model, the parameters' checks, and the
navigator's shape (waits, speed, per-flier determinism, the experiment's path)."""

from __future__ import annotations

import numpy as np
import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.experiment.batch import compiled_path
from plume_pilot.experiment.spec import ExperimentSpec, resolve_groups
from plume_pilot.infotaxis import InfotaxisNavigator, make_navigator
from plume_pilot.infotaxis_model import EncounterModel, InfotaxisParams, k0, log_k0
from plume_pilot.infotaxis_validation import search_times
from plume_pilot.navigation import Navigator, NavigatorParams, Phase, Strategy

# K0 from Abramowitz & Stegun Table 9.8 / DLMF (10 significant digits).
_K0_TABLE = {
    0.01: 4.721244730,
    0.1: 2.427069025,
    0.5: 0.9244190712,
    1.0: 0.4210244382,
    2.0: 0.1138938727,
    3.0: 0.03473950439,
    5.0: 0.003691098334,
    10.0: 1.778006232e-05,
}


def test_k0_matches_the_table() -> None:
    x = np.array(list(_K0_TABLE))
    assert np.allclose(k0(x), list(_K0_TABLE.values()), rtol=2e-7, atol=0)


def test_log_k0_is_continuous_at_the_branch_and_finite_far_out() -> None:
    assert abs(log_k0(2.0 - 1e-12) - log_k0(2.0 + 1e-12)) < 1e-6
    assert np.isfinite(log_k0(1e4)) and log_k0(1e4) < -1e4 + 1


def test_encounter_rate_peaks_downwind_and_on_the_axis() -> None:
    m = EncounterModel()
    down, up = m.rate_hz(5.0, 0.0, 1.0), m.rate_hz(-5.0, 0.0, 1.0)
    side = m.rate_hz(5.0, 1.0, 1.0)
    assert down > 100 * up and down > side


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"cell_m": 0.7}, "grid_upwind_m"),
        ({"grid_half_width_m": 5.1}, "grid_half_width_m"),
        ({"decision_interval_s": 0.0}, "decision_interval_s"),
        ({"cell_m": -1.0}, "cell_m"),
    ],
)
def test_grid_refuses_bad_values(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key):
        InfotaxisParams(**kwargs)


@pytest.mark.parametrize("name", ["diffusivity_m2_s", "lifetime_s", "amplitude_hz", "sensor_m"])
def test_model_refuses_non_positive(name: str) -> None:
    with pytest.raises(ValueError, match=name):
        EncounterModel(**{name: 0.0})


def test_spec_names_the_key_of_a_bad_grid() -> None:
    spec = ExperimentSpec(
        sweep={"wind.turbulence_intensity": [0.15]},
        fixed={"navigator.strategy": "infotaxis", "navigator.infotaxis": {"cell_m": 0.7}},
    )
    with pytest.raises(ConfigError, match="infotaxis"):
        resolve_groups(spec, "f.yaml")


def test_infotaxis_groups_fly_the_numpy_path() -> None:
    spec = ExperimentSpec(sweep={"navigator.strategy": ["crossing_time", "infotaxis"]})
    groups = resolve_groups(spec, "f.yaml")
    assert not compiled_path(groups[1])
    assert isinstance(make_navigator(groups[1].navigator, np.arange(3, dtype=np.uint64)), InfotaxisNavigator)
    assert isinstance(make_navigator(groups[0].navigator, np.arange(3, dtype=np.uint64)), Navigator)
    with pytest.raises(ValueError, match="infotaxis"):
        Navigator(groups[1].navigator, np.arange(3, dtype=np.uint64))


def _fly(seeds: np.ndarray, hits: np.ndarray, n_steps: int = 80, dt: float = 0.05) -> list[np.ndarray]:
    """Velocities of a navigator given detections hits[k] (n,) and a steady wind +x."""
    nav = make_navigator(NavigatorParams(strategy=Strategy.INFOTAXIS), seeds)
    wind = np.tile([1.0, 0.0], (seeds.size, 1))
    return [nav.step(k * dt, hits[k], wind).velocity_m_s for k in range(n_steps)]


def test_waits_then_flies_at_ground_speed_along_the_wind_frame() -> None:
    seeds = np.array([1, 2, 3], dtype=np.uint64)
    hits = np.zeros((80, 3), dtype=bool)
    hits[10, 0] = hits[11, 0] = True  # flier 0 detects; 1 and 2 never do
    hits[30, 1] = True
    vel = _fly(seeds, hits)
    assert np.all(vel[5] == 0.0)
    speed = np.hypot(vel[40][:, 0], vel[40][:, 1])
    assert speed[0] == pytest.approx(0.3) and speed[1] == pytest.approx(0.3) and speed[2] == 0.0
    # Moves are along or across the wind: one component is zero.
    assert np.all(np.min(np.abs(np.array(vel[40:])[:, :2]), axis=2) < 1e-12)


def test_a_flier_flies_the_same_alone_or_in_a_batch() -> None:
    rng = np.random.default_rng(5)
    seeds = rng.integers(0, 2**63, size=6, dtype=np.uint64)
    hits = rng.random((120, 6)) < 0.05
    many = np.array(_fly(seeds, hits, 120))
    alone = np.array(_fly(seeds[3:4], hits[:, 3:4], 120))
    assert np.array_equal(many[:, 3], alone[:, 0])


def test_phases_and_counters() -> None:
    seeds = np.array([7], dtype=np.uint64)
    nav = make_navigator(NavigatorParams(strategy=Strategy.INFOTAXIS), seeds)
    wind = np.array([[1.0, 0.0]])
    phases = [nav.step(k * 0.05, np.array([k in (3, 4, 20)]), wind).phase[0] for k in range(40)]
    assert phases[0] == Phase.WAIT and phases[3] == Phase.IN_PUFF and phases[10] == Phase.CAST
    c = nav.counters()
    assert c["detections"][0] == 2 and c["search_cycles"][0] == 2
    assert c["t_c_s"][0] == pytest.approx(0.05)
    assert c["search_time_s"][0] == pytest.approx(
        (15 + 18) * 0.05
    )  # steps 5-19 and 21-38 begin a clean interval


def test_search_time_grows_with_distance_in_the_model_world() -> None:
    """Vergassola et al.'s result in their own world (Poisson hits of Eq. M1): the mean
    search time grows with the starting distance; the slope of a least-squares line through
    every flier's time is positive by more than 3 standard errors."""
    times = search_times((2.0, 6.0, 12.0), 25, seed=3, dt_s=0.2, time_limit_s=300.0)
    d = np.concatenate([np.full(t.size, k) for k, t in times.items()])
    t = np.concatenate(list(times.values()))
    ok = ~np.isnan(t)
    assert ok.mean() > 0.8
    means = [np.nanmean(v) for v in times.values()]
    assert means[0] < means[1] < means[2]
    x, y = d[ok], t[ok]
    slope, icpt = np.polyfit(x, y, 1)
    resid = y - (slope * x + icpt)
    se = np.sqrt(resid.var(ddof=2) / ((x - x.mean()) ** 2).sum())
    assert slope > 3 * se


def test_spec_refuses_a_grid_shorter_than_the_farthest_start() -> None:
    spec = ExperimentSpec(
        fixed={"navigator.strategy": "infotaxis", "navigator.infotaxis": {"grid_upwind_m": 10.0}},
    )
    with pytest.raises(ConfigError, match="grid_upwind_m.*farthest start"):
        resolve_groups(spec, "f.yaml")
