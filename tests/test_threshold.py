"""The sensor threshold a simulation leaves to its world has one owner
(``plume_pilot.threshold``): every face fills it there, so all agree.

Each face's own path is run up to the point where it has filled the threshold (what follows,
a flight or a batch, is stopped by a stand-in). Run once as they are, every face gives the
world's reference threshold of the same scenario; run with the owner's source of the value
replaced, every face gives the replacement, so none fills the default on its own."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from plume_common import resources
from plume_pilot import threshold
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.experiment import ExperimentSpec, StartRegion, resolve_groups
from sim.config import WorldConfig
from sim.plume import reference_threshold

SCENARIO = resources.demo_scenario()
STAND_IN = 0.0123


class Caught(Exception):
    """Raised by a stand-in with what the face had filled in."""

    def __init__(self, value: Any) -> None:
        self.value = value


def _raise(value: Any) -> None:
    raise Caught(value)


def _caught(fn: Any) -> Any:
    with pytest.raises(Caught) as e:
        fn()
    return e.value.value


def _world() -> WorldConfig:
    return load_scenario(SCENARIO).world


def _spec() -> ExperimentSpec:
    q = _world().plume.emission_rate_per_s
    return ExperimentSpec(
        name="s",
        sweep={"wind.turbulence_intensity": [0.3]},
        fixed={"plume.emission_rate_per_s": q},
        n_fields=1,
        fliers_per_field=4,
        time_limit_s=10.0,
        start=StartRegion(6.0, 9.0, 0.3),
    )


# ---- the faces: each returns the threshold its own path filled in for the scenario's world
def experiment_group(mp: pytest.MonkeyPatch) -> float:
    (g,) = resolve_groups(_spec())
    return float(g.detector.threshold)


def experiment_batch(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.experiment import batch
    from plume_pilot.navigation import NavigatorParams

    start = StartRegion(6.0, 9.0, 0.3)
    fw = batch.build_fields(_world(), NavigatorParams(), 0, 0, (0,), 4, start, 10.0)
    return float(fw.detector.threshold)


def experiment_snapshot(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.experiment import run

    mp.setattr(run, "make_plume", lambda world, ss, duration_s, thr: _raise(thr))
    return _caught(lambda: run.velocity_snapshot(_world(), 0, 0))


def infotaxis_fit(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot import infotaxis_fit as fit

    mp.setattr(fit, "make_plume", lambda world, ss, duration_s, thr: _raise(thr))
    return _caught(lambda: fit.measure_hit_rates(_world(), n_fields=1, duration_s=1.0))


def report_backdrop(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.report import plume_mean

    # A concentration of 1 everywhere: the backdrop draws log10(1 / C*).
    mp.setattr(plume_mean, "mean_concentration", lambda world, x, y, z: np.ones((y.size, x.size)))
    ax = SimpleNamespace(pcolormesh=lambda x, y, z, **kw: _raise(z))
    z = _caught(lambda: plume_mean.backdrop(None, ax, _world(), (0.0, 1.0), 1.0, 2, 2))
    return float(10.0 ** -z[0, 0])


def campaign_cell(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.campaign.spec import load_campaign

    flight = load_campaign(resources.resolve("missions/campaign/demo.yaml")).flight(0)
    # The demo campaign flies the demo scenario (its cells vary the wind, not the plume).
    assert flight.scenario.world.plume == _world().plume
    return float(flight.mission.sensor.threshold)


def demo(mp: pytest.MonkeyPatch, tmp_path: Path) -> float:
    from plume_pilot import demo as demo_mod

    mp.setattr(demo_mod, "belief_reach_error", lambda mission, scenario: _raise(mission))
    m = _caught(lambda: demo_mod.run_demo(scenario_path=SCENARIO, out_dir=tmp_path / "demo", quiet=True))
    return float(m.sensor.threshold)


def harness_threshold(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.testing.harness import SitlHandle

    return float(SitlHandle.threshold(SimpleNamespace(scenario_path=SCENARIO)))


def harness_flight(mp: pytest.MonkeyPatch, tmp_path: Path) -> float:
    from plume_pilot.testing import harness

    vehicle = SimpleNamespace(connect=lambda timeout_s=None: None, close=lambda: None)
    sitl = SimpleNamespace(
        scenario_path=SCENARIO, workdir=tmp_path, vehicle=lambda tlog: vehicle, stop=lambda: None
    )
    m = _caught(
        lambda: harness.fly_against_sitl(resources.demo_mission(), sitl, runner=lambda m, v: _raise(m))
    )
    return float(m.sensor.threshold)


def soak(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.bench import soak as soak_mod

    return float(soak_mod._mission(soak_mod.SoakConfig(), SCENARIO).sensor.threshold)


def bench_flight(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.bench import flight

    class Sitl:
        def __init__(self, *a: Any, **kw: Any) -> None:
            pass

        def __enter__(self) -> Sitl:
            return self

        def __exit__(self, *exc: Any) -> None:
            pass

    mp.setattr(flight, "MavlinkVehicle", lambda url: SimpleNamespace(open=lambda: 0))
    mp.setattr(flight, "SitlProcess", Sitl)
    mp.setattr(flight, "fly_mission", lambda mission, *a, **kw: _raise(mission))
    m = _caught(lambda: flight.bench_fly(1.0, 1, scenario=SCENARIO))
    return float(m.sensor.threshold)


def bench_infotaxis_step(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot.bench import infotaxis_step

    mp.setattr(infotaxis_step, "MissionRunner", lambda mission, *a, **kw: _raise(mission))
    m = _caught(lambda: infotaxis_step.bench_infotaxis_step(n_flights=1, scenario=SCENARIO))
    return float(m.sensor.threshold)


def sitl_world_threshold(mp: pytest.MonkeyPatch) -> float:
    from plume_pilot import bundled_sitl

    return bundled_sitl.world_threshold(load_scenario(SCENARIO))


FACES = [
    experiment_group,
    experiment_batch,
    experiment_snapshot,
    infotaxis_fit,
    report_backdrop,
    campaign_cell,
    demo,
    harness_threshold,
    harness_flight,
    soak,
    bench_flight,
    bench_infotaxis_step,
    sitl_world_threshold,
]


def _run(face: Any, mp: pytest.MonkeyPatch, tmp_path: Path) -> float:
    if face in (demo, harness_flight):
        return face(mp, tmp_path)
    return face(mp)


@pytest.mark.parametrize("face", FACES, ids=lambda f: f.__name__)
def test_every_face_gives_the_worlds_reference_threshold(
    face: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    assert _run(face, monkeypatch, tmp_path) == pytest.approx(reference_threshold(_world().plume), rel=1e-12)


@pytest.mark.parametrize("face", FACES, ids=lambda f: f.__name__)
def test_every_face_fills_it_through_the_one_owner(
    face: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(threshold, "reference_threshold", lambda plume: STAND_IN)
    assert _run(face, monkeypatch, tmp_path) == pytest.approx(STAND_IN, rel=1e-12)


def test_the_recorded_defaults_and_a_stated_threshold() -> None:
    from plume_pilot.detector import DetectorParams
    from plume_pilot.experiment.spec import resolved_config

    spec = _spec()
    cfg = resolved_config(spec, resolve_groups(spec), 0)
    assert cfg["shared_defaults"]["sensor"]["threshold"] == reference_threshold(WorldConfig().plume)
    # A sensor that states its threshold keeps it, in every world.
    stated = DetectorParams(threshold=0.5)
    assert threshold.sensor_in_world(stated, _world()).threshold == 0.5
    assert threshold.sensor_in_world(None, _world()).threshold == reference_threshold(_world().plume)
