"""A source on the ground: the plume's reflecting ground (image puffs), the source-height
validation, the experiment runner's refusal, and the campaign's source_height and
odour_sensor grid factors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plume_common.dataconf import ConfigError
from plume_common.errors import ParameterError
from plume_pilot.campaign import load_campaign
from plume_pilot.experiment.spec import load_spec
from sim import kernels
from sim.config import WorldConfig
from sim.plume import PlumeParams, PuffField, reference_concentration
from sim.sitl.scenario import Scenario
from sim.wind import WindField, WindParams

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "demo.yaml"
SCENARIO = ROOT / "missions" / "sitl" / "demo.yaml"


def _field(seconds: float = 6.0, n_fields: int = 2, **plume) -> PuffField:
    wp = WindParams(turbulence_intensity=0.15)
    wind = WindField(wp, [np.random.default_rng([4, k]) for k in range(n_fields)], 60.0)
    f = PuffField(PlumeParams(**plume), wind)
    for _ in range(round(seconds / 0.05)):
        f.step(0.05)
    return f


def _points(f: PuffField, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(9)
    pts = np.column_stack([rng.uniform(0, 6, n), rng.uniform(-1, 1, n)])
    return np.broadcast_to(pts, (f.n_fields, n, 2)).copy()


def test_reflection_doubles_a_ground_source_at_ground_level():
    off = _field(source_height_m=0.0)
    on = _field(source_height_m=0.0, ground_reflection=True)
    np.testing.assert_array_equal(off.xy, on.xy)  # same puffs: reflection changes no transport
    xy = _points(off)
    c_off, c_on = off.concentration(xy, 0.0), on.concentration(xy, 0.0)
    near = np.abs(c_on - on.threshold) <= 1e-9 * on.threshold  # re-summed exactly there
    np.testing.assert_allclose(c_on[~near], 2.0 * c_off[~near], rtol=1e-14)
    assert c_off.max() > 0


def test_reflection_keeps_a_puffs_mass_above_ground():
    # One puff (the next is released after the test), its mass integrated over z >= 0.
    # sigma_z is 0.045 m at 3 s (TI 0.15): 0.04 m is within a sigma of the ground.
    for z0 in (0.0, 0.04):
        masses = {}
        for refl in (False, True):
            f = _field(
                seconds=3.0, n_fields=1, release_period_s=1e6, source_height_m=z0, ground_reflection=refl
            )
            sh = f.a_h * f.age_s[0]
            sz = f.a_z * f.age_s[0]
            c0 = f.xy[0, 0]
            g = np.linspace(-6 * sh, 6 * sh, 121)
            gx, gy = np.meshgrid(c0[0] + g, c0[1] + g, indexing="ij")
            xy = np.stack([gx.ravel(), gy.ravel()], axis=-1)[None]
            zs = np.linspace(0.0, z0 + 8 * sz, 801)
            col = np.array([f.concentration(xy, z).sum() for z in zs]) * (g[1] - g[0]) ** 2
            masses[refl] = np.trapezoid(col, zs)
        m = f.params.puff_mass
        assert masses[True] == pytest.approx(m, rel=1e-4)
        assert masses[False] < 0.9 * m  # free space loses what lies below ground


def test_every_concentration_path_carries_the_reflection():
    f = _field(source_height_m=0.5, ground_reflection=True)
    xy = _points(f, 60)
    dense = f.concentration(xy, 1.7)
    ref = np.array([[reference_concentration(f, k, xy[k, i], 1.7) for i in range(60)] for k in range(2)])
    np.testing.assert_allclose(dense, ref, rtol=1e-12, atol=1e-300)
    pts = f.concentration_points(np.repeat([0, 1], 60), xy.reshape(-1, 2), 1.7)
    np.testing.assert_allclose(pts, ref.ravel(), rtol=1e-9, atol=1e-12 * f.threshold)
    same = f.concentration_same_points(xy[0], 1.7)
    np.testing.assert_allclose(same, ref, rtol=1e-12, atol=1e-300)
    assert (ref > 0).any()


def test_reflection_off_is_the_free_space_sum_bit_for_bit(backend):
    for name in ("numpy", "compiled"):
        kernels.set_backend(name)
        f = _field(source_height_m=0.4)
        xy = _points(f, 50)
        amp, ih, iz = f.puff_terms()
        d = xy[:, :, None, :] - f.xy[:, None, :, :]
        r2 = d[..., 0] ** 2 + d[..., 1] ** 2
        expect = (amp * np.exp(-(r2 * ih + ((1.3 - 0.4) ** 2) * iz))).sum(axis=2)
        got = f.concentration(xy, 1.3)
        near = np.abs(expect - f.threshold) <= 1e-9 * f.threshold
        np.testing.assert_array_equal(got[~near], expect[~near])


def test_a_source_below_ground_is_refused():
    with pytest.raises(ParameterError) as e:
        PlumeParams(source_height_m=-0.5)
    assert e.value.parameter == "source_height_m" and "below ground" in str(e.value)
    with pytest.raises(ParameterError) as e:
        Scenario(source_ned_m=[0.0, 0.0, 1.0])
    assert e.value.parameter == "source_ned_m" and "below ground" in str(e.value)
    world = WorldConfig(plume=PlumeParams(source_height_m=2.0))
    with pytest.raises(ParameterError, match="-world.plume.source_height_m"):
        Scenario(world=world, source_ned_m=[0.0, 0.0, 0.0])
    assert Scenario(world=world, source_ned_m=[0.0, 0.0, -2.0]).source_ned_m[2] == -2.0
    assert Scenario(world=world, source_ned_m=[0.0, 0.0]).source_ned_m == [0.0, 0.0]


def test_the_experiment_runner_refuses_a_reflecting_ground(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text("name: e\nfixed:\n  plume.ground_reflection: true\nn_fields: 1\nfliers_per_field: 1\n")
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    assert e.value.key == "fixed.plume.ground_reflection" and str(p) in str(e.value)


# ------------------------------------------------------------------ campaign grid factors
def _campaign(tmp_path: Path, grid: str, extra: str = "") -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(
        f"name: t\nmission: {MISSION}\nscenario: {SCENARIO}\ngrid:\n{grid}\nseed: 1\n"
        f"sitl: {{mode: speed, speed: 10}}\n{extra}"
    )
    return p


def test_source_height_and_odour_sensor_grid_factors(tmp_path):
    grid = "  source_height: [ground, flight, 1.0]\n  odour_sensor: [ideal, mox]\n"
    c = load_campaign(_campaign(tmp_path, grid, "mission_knows_sensor_lag: true\n"), flights=6)
    fl = c.flights()
    assert [f.cell["source_height"] for f in fl] == ["ground", "ground", "flight", "flight", 1.0, 1.0]
    ground, flight, metres = fl[0].scenario, fl[2].scenario, fl[4].scenario
    assert ground.world.plume.source_height_m == 0.0 and ground.world.plume.ground_reflection
    assert ground.source_ned_m[2] == 0.0
    assert flight.world.plume.source_height_m == c.mission.search_altitude_m
    assert flight.source_ned_m[2] == -c.mission.search_altitude_m
    assert not flight.world.plume.ground_reflection
    assert metres.world.plume.source_height_m == 1.0 and metres.source_ned_m[2] == -1.0
    assert fl[1].scenario.sensors.odour_preset == "mox"
    # The mission is told the preset's rise and decay; the ideal sensor needs nothing.
    assert fl[1].mission.sensor.time_constants() == (1.0, 5.0) and fl[1].mission.sensor.lag_s == 0.0
    assert not fl[0].mission.sensor.compensates
    # The scenario files it writes load back to the same scenario.
    from plume_pilot.bundled_sitl import load_scenario
    from plume_pilot.campaign.spec import scenario_yaml

    y = tmp_path / "s.yaml"
    y.write_text(scenario_yaml(fl[1].scenario))
    assert load_scenario(y) == fl[1].scenario


def test_odour_sensor_overrides_the_scenarios_own_lag(tmp_path):
    c = load_campaign(_campaign(tmp_path, "  odour_lag_s: [0.5]\n  odour_sensor: [pid]\n"), flights=1)
    s = c.flights()[0].scenario.sensors
    assert s.odour_time_constants() == (0.1, 0.1) and s.odour_lag_s is None


@pytest.mark.parametrize(
    ("grid", "key"),
    [
        ("  odour_sensor: [pid, nose]\n", "grid.odour_sensor[1]"),
        ("  odour_sensor: [0.5]\n", "grid.odour_sensor[0]"),
        ("  source_height: [ground, -1]\n", "grid.source_height[1]"),
        ("  source_height: [underground]\n", "grid.source_height[0]"),
        ("  source_height: [true]\n", "grid.source_height[0]"),
        ("  source_height: []\n", "grid.source_height"),
    ],
)
def test_bad_grid_values_name_file_and_key(tmp_path, grid, key):
    p = _campaign(tmp_path, grid)
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert e.value.key == key and str(p) in str(e.value)


def test_a_campaign_with_a_bad_factor_exits_2(tmp_path, capsys):
    from plume_pilot.cli import main

    p = _campaign(tmp_path, "  source_height: [-2]\n")
    assert main(["campaign", str(p), "--flights", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "grid.source_height[0]" in err and "below ground" in err
    assert not (tmp_path / "out").exists()


def test_the_paper_runs_recorded_configuration_is_unchanged_while_the_new_keys_are_off():
    from plume_pilot.detector import DetectorParams
    from plume_pilot.running.files import jsonable as _jsonable

    assert "ground_reflection" not in _jsonable(PlumeParams())
    assert _jsonable(PlumeParams(ground_reflection=True))["ground_reflection"] is True
    assert set(_jsonable(DetectorParams())) == {"threshold", "stale_s", "min_hits", "lag_s"}
    assert _jsonable(DetectorParams(preset="mox"))["preset"] == "mox"


def test_the_sitl_world_sees_the_reflecting_ground():
    from sim.sitl.world import World

    def world(refl: bool) -> World:
        cfg = WorldConfig(plume=PlumeParams(source_height_m=0.0, ground_reflection=refl))
        sc = Scenario(world=cfg, source_ned_m=[0.0, 0.0, 0.0], duration_hint_s=60.0)
        w = World(sc, np.random.default_rng(1), np.random.default_rng(2))
        w.advance_to(8.0)
        return w

    off, on = world(False), world(True)
    # Downwind is east (wind from 270): points along the axis, at the ground and at 0.1 m.
    for h in (0.0, 0.1):
        c_off = [off.concentration_ned(0.0, e, h) for e in np.linspace(0.5, 5.0, 10)]
        c_on = [on.concentration_ned(0.0, e, h) for e in np.linspace(0.5, 5.0, 10)]
        assert max(c_off) > 0
        if h == 0.0:
            np.testing.assert_allclose(c_on, 2 * np.array(c_off), rtol=1e-12)
        else:
            assert all(a >= b for a, b in zip(c_on, c_off, strict=True))
