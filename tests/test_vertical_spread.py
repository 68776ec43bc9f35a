"""The puffs' surface-layer vertical spread (``plume.vertical_spread: surface_layer``,
sim.vertical): sigma_w scaling, mass kept above a reflecting ground, the keys' validation,
nothing changed while it is off; and the mission's descent once the plume is found
(``arrival.descend_to_m``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plume_common.errors import ParameterError
from plume_pilot.running.files import jsonable as _jsonable
from sim import vertical
from sim.plume import PlumeParams, PuffField, puff_sigmas, spread_coefficients
from sim.wind import WindField, WindParams


def _field(ti: float = 0.15, u: float = 1.0, seconds: float = 3.0, **plume) -> PuffField:
    wp = WindParams(turbulence_intensity=ti, mean_speed_m_s=u)
    wind = WindField(wp, [np.random.default_rng([7, 0])], 60.0)
    f = PuffField(PlumeParams(**plume), wind)
    for _ in range(round(seconds / 0.05)):
        f.step(0.05)
    return f


@pytest.mark.parametrize(("ti", "u", "k_h"), [(0.15, 1.0, 0.1), (0.3, 2.5, 0.1), (0.05, 1.0, 0.4)])
def test_vertical_growth_is_sigma_w_of_the_neutral_surface_layer(ti, u, k_h):
    p = PlumeParams(vertical_spread="surface_layer", spread_coeff=k_h)
    a_h, a_z = spread_coefficients(p, ti, u)
    # sigma_u = 2.4 u*, sigma_w = 1.25 u*, TI = sigma_u / U: sigma_w = 0.521 TI U, whatever k_h.
    assert a_z == pytest.approx(1.25 / 2.4 * ti * u, rel=1e-12)
    assert a_h == pytest.approx(k_h * ti * u)
    _, sz = puff_sigmas(p, a_h, a_z, np.array([1.0, 4.0, 10.0]))
    np.testing.assert_allclose(sz, 1.25 / 2.4 * ti * u * np.array([1.0, 4.0, 10.0]))  # Taylor: sigma_w t
    # The paper's rule is unchanged: A_z = vertical_ratio A_h.
    assert spread_coefficients(PlumeParams(vertical_ratio=3.0, spread_coeff=k_h), ti, u)[1] == pytest.approx(
        3.0 * a_h
    )


def test_a_ground_puff_keeps_its_mass_above_a_reflecting_ground():
    # One puff (the next comes after the test) from a source on the ground, 3 s old:
    # sigma_z = 0.52 * 0.15 * 3 = 0.23 m, sigma_h = 0.045 m.
    masses = {}
    for refl in (False, True):
        f = _field(release_period_s=1e6, vertical_spread="surface_layer", ground_reflection=refl)
        sh, sz = f.a_h * f.age_s[0], f.a_z * f.age_s[0]
        assert sz == pytest.approx(vertical.SIGMA_W_PER_SIGMA_U * 0.15 * 3.0)
        c0 = f.xy[0, 0]
        g = np.linspace(-6 * sh, 6 * sh, 121)
        gx, gy = np.meshgrid(c0[0] + g, c0[1] + g, indexing="ij")
        xy = np.stack([gx.ravel(), gy.ravel()], axis=-1)[None]
        zs = np.linspace(0.0, 8 * sz, 801)
        col = np.array([f.concentration(xy, z).sum() for z in zs]) * (g[1] - g[0]) ** 2
        masses[refl] = np.trapezoid(col, zs)
    assert masses[True] == pytest.approx(f.params.puff_mass, rel=1e-4)
    assert masses[False] == pytest.approx(0.5 * f.params.puff_mass, rel=1e-3)  # half is below ground


def test_a_ground_source_reaches_flight_altitude_only_with_the_surface_layer_spread():
    # 20 s of a ground source at TI 0.15: at 2 m, 8-12 m downwind on the puffs' track.
    c = {}
    for spread in ("paper", "surface_layer"):
        f = _field(seconds=20.0, vertical_spread=spread, ground_reflection=True)
        age = f.age_s
        pick = (age > 7.0) & (age < 13.0)
        xy = f.xy[:, pick]
        c[spread] = f.concentration(xy, 2.0).max() / f.threshold
    assert c["paper"] < 1e-6
    assert c["surface_layer"] > 1.0


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        ({"vertical_spread": "taylor"}, "vertical_spread"),
        ({"vertical_spread": "surface_layer", "vertical_ratio": 10.0}, "vertical_ratio"),
        ({"vertical_spread": "surface_layer", "growth_exponent_z": 0.5}, "growth_exponent_z"),
    ],
)
def test_bad_vertical_spread_keys_are_refused_by_name(kw, key):
    with pytest.raises(ParameterError) as e:
        PlumeParams(**kw)
    assert e.value.parameter == key


def test_a_scenario_with_a_bad_vertical_spread_exits_2_naming_file_and_key(tmp_path, capsys):
    from plume_pilot.cli import main

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    sc = tmp_path / "s.yaml"
    sc.write_text(
        "world:\n  plume: {source_height_m: 0.0, ground_reflection: true, vertical_spread: taylor}\n"
        "source_ned_m: [0.0, 0.0, 0.0]\n"
    )
    c = tmp_path / "c.yaml"
    c.write_text(f"name: t\nmission: {root / 'missions' / 'demo.yaml'}\nscenario: {sc}\nflights: 1\n")
    assert main(["campaign", str(c), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(sc) in err and "world.plume.vertical_spread" in err and "surface_layer" in err
    assert not (tmp_path / "out").exists()


def test_off_by_default_and_absent_from_recorded_configurations():
    assert PlumeParams().vertical_spread == "paper"
    assert "vertical_spread" not in _jsonable(PlumeParams())
    assert _jsonable(PlumeParams(vertical_spread="surface_layer"))["vertical_spread"] == "surface_layer"
    a, b = _field(), _field(vertical_spread="paper")
    assert (a.a_h, a.a_z) == (b.a_h, b.a_z)
    np.testing.assert_array_equal(a.xy, b.xy)


# ------------------------------------------------------------------ the mission's descent
def test_descend_to_m_flies_low_once_the_plume_is_found():
    from test_mission_runner import fly, mission

    out, v, r, events, samples = fly(mission(search_altitude_m=2.0, arrival={"descend_to_m": 0.5}))
    search = [s for s in samples if s.phase == "SEARCH"]
    first = next(i for i, s in enumerate(search) if s.detected)
    before, later = search[:first], search[first + 40 :]
    assert before and later, "no search before the first detection, or too little after it"
    # Before the first detection the search altitude is held (from the detection's own step
    # on, 0.5 m is commanded); 4 s after it, the vehicle is at 0.5 m.
    assert all(s.cmd_d_m_s == pytest.approx(max(-1.0, min(1.0, -2.0 - s.down_m))) for s in before)
    assert search[first].cmd_d_m_s == pytest.approx(max(-1.0, min(1.0, -0.5 - search[first].down_m)))
    assert all(abs(-s.down_m - 0.5) < 0.15 for s in later[10:])
    # Without the key nothing changes: the search altitude throughout.
    out0, _, _, _, samples0 = fly(mission(search_altitude_m=2.0))
    assert all(abs(-s.down_m - 2.0) < 0.15 for s in samples0 if s.phase == "SEARCH")


def test_descend_to_m_is_validated():
    from test_mission_runner import BASE

    from plume_pilot.mission import mission_from_dict

    for bad, text in ((-0.5, "descend_to_m"), (0.0, "descend_to_m"), (500.0, "arrival.descend_to_m")):
        d = {**BASE, "arrival": {**BASE["arrival"], "descend_to_m": bad}}
        with pytest.raises(ValueError) as e:
            mission_from_dict(d, "m.yaml")
        assert text in str(e.value) and "m.yaml" in str(e.value)
    m = mission_from_dict({**BASE, "arrival": {**BASE["arrival"], "descend_to_m": 0.7}}, "m.yaml")
    assert m.tracking_altitude_m(False) == m.search_altitude_m and m.tracking_altitude_m(True) == 0.7
    assert math.isclose(mission_from_dict(dict(BASE), "m").tracking_altitude_m(True), 2.0)


def test_the_ground_source_campaign_flies_a_ground_source_low():
    from plume_common import resources
    from plume_pilot.campaign import load_campaign

    c = load_campaign(resources.resolve("missions/campaign/field_ground.yaml"))
    assert c.mission_path.exists() and c.scenario_path.exists() and len(c.flights()) == c.n_flights
    for f in c.flights()[:8]:
        p = f.scenario.world.plume
        assert (p.source_height_m, p.ground_reflection, p.vertical_spread) == (0.0, True, "surface_layer")
        assert f.scenario.source_ned_m[2] == 0.0
        assert f.mission.arrival.descend_to_m == 0.5 < f.mission.search_altitude_m
    # The field mission itself does not descend.
    field = load_campaign(resources.resolve("missions/campaign/field.yaml"))
    assert field.mission.arrival.descend_to_m is None


def test_the_experiment_runner_takes_the_surface_layer_spread(tmp_path):
    # Its kernels take A_z from the puff field (plume_pilot.experiment.fused), so it is not refused.
    from plume_pilot.experiment.env import make_plume
    from plume_pilot.experiment.spec import load_spec
    from sim.config import WorldConfig

    p = tmp_path / "e.yaml"
    p.write_text(
        "name: e\nfixed:\n  plume.vertical_spread: surface_layer\nn_fields: 1\nfliers_per_field: 1\n"
    )
    load_spec(p)
    world = WorldConfig(plume=PlumeParams(vertical_spread="surface_layer"))
    _, puffs = make_plume(world, [np.random.SeedSequence(1)], 10.0, 0.06)
    ti, u = world.wind.turbulence_intensity, world.wind.mean_speed_m_s
    assert puffs.a_z == pytest.approx(vertical.SIGMA_W_PER_SIGMA_U * ti * u)
    bad = tmp_path / "b.yaml"
    bad.write_text("name: e\nfixed:\n  plume.vertical_spread: taylor\nn_fields: 1\nfliers_per_field: 1\n")
    with pytest.raises(ValueError) as e:
        load_spec(bad)
    assert "plume.vertical_spread" in str(e.value) and str(bad) in str(e.value)
