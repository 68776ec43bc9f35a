"""The campaign's ``strategy`` grid key: a cell flies the mission with that navigator
strategy (infotaxis included), validated, and an infotaxis cell's belief must hold its
world's source."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.campaign import load_campaign
from plume_pilot.campaign.flights import fly_ideal
from plume_pilot.infotaxis import InfotaxisNavigator
from plume_pilot.mission import MissionRunner
from plume_pilot.navigation import Navigator, Strategy
from plume_pilot.vehicle.fake import FakeVehicle

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "missions" / "sitl" / "demo.yaml"


def write_campaign(tmp_path: Path, grid: str, mission: str | Path = "infotaxis.yaml") -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(
        f"name: test\nmission: {ROOT / 'missions' / mission}\nscenario: {SCENARIO}\ngrid:\n{grid}\n"
        "seed: 40\nmax_mission_time_s: 40\nsitl: {mode: lockstep}\n"
    )
    return p


def test_a_strategy_cell_flies_that_navigator(tmp_path):
    c = load_campaign(
        write_campaign(tmp_path, "  strategy: [crossing_time, infotaxis, upwind]\n", "demo.yaml")
    )
    flights = c.flights()[:3]
    assert [f.cell["strategy"] for f in flights] == ["crossing_time", "infotaxis", "upwind"]
    assert [f.mission.strategy.navigator.strategy for f in flights] == [
        Strategy.CROSSING_TIME,
        Strategy.INFOTAXIS,
        Strategy.UPWIND,
    ]
    # The mission the cell builds is flown with the infotaxis navigator (the runner's).
    v = FakeVehicle(lambda t, ned: 0.0, lambda t, ned: (0.0, 1.0))
    assert isinstance(MissionRunner(flights[1].mission, v).navigator, InfotaxisNavigator)
    assert isinstance(MissionRunner(flights[0].mission, v).navigator, Navigator)
    # The other keys are the mission's: only the strategy differs between the cells.
    assert (
        flights[1].mission.strategy.navigator.ground_speed_m_s
        == c.mission.strategy.navigator.ground_speed_m_s
    )
    assert flights[1].mission.arrival == flights[0].mission.arrival


def test_the_entropy_rule_stays_with_infotaxis_only(tmp_path):
    text = (ROOT / "missions" / "infotaxis.yaml").read_text()
    m = tmp_path / "entropy.yaml"
    m.write_text(text.replace("max_entropy_bits: null", "max_entropy_bits: 2.0"))
    c = load_campaign(write_campaign(tmp_path, "  strategy: [infotaxis, crossing_time]\n", m))
    info, cast = c.flight(0).mission, c.flight(1).mission
    assert info.arrival.max_entropy_bits == 2.0 == c.mission.arrival.max_entropy_bits
    assert cast.arrival.max_entropy_bits is None  # nothing to read without a belief
    assert cast.arrival == info.arrival.__class__(**{**vars(info.arrival), "max_entropy_bits": None})


@pytest.mark.parametrize(
    ("grid", "key", "reason"),
    [
        ("  strategy: [crossing_time, infotaxi]\n", "grid.strategy[1]", "must be one of"),
        ("  strategy: [infotaxis]\n  start_distance_m: [15.0, 30.0]\n", "grid_upwind_m", "30.0 m downwind"),
        ("  strategy: [infotaxis]\n  start_crosswind_m: [7.0]\n", "grid_half_width_m", "7.0 m crosswind"),
    ],
)
def test_bad_strategy_cells_are_refused(tmp_path, grid, key, reason):
    p = write_campaign(tmp_path, grid)
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert e.value.key.endswith(key) and reason in str(e.value)


def test_a_far_start_is_fine_for_the_cast_and_surge_strategies(tmp_path):
    c = load_campaign(write_campaign(tmp_path, "  strategy: [crossing_time]\n  start_distance_m: [30.0]\n"))
    assert c.flight(0).mission.strategy.navigator.strategy is Strategy.CROSSING_TIME


def test_an_infotaxis_cell_flies_on_the_ideal_vehicle(tmp_path):
    c = load_campaign(write_campaign(tmp_path, "  strategy: [infotaxis]\n"))
    rec = fly_ideal(c.flight(0), c.spec.arrival_radius_m)
    assert rec["how"] == "mission"
    # It flew from its start 15 m downwind towards the source, and estimated where it is
    # (the belief's maximum: no detection, no estimate, and the error would be nan).
    assert rec["closest_approach_m"] < 12.0
    assert math.isfinite(rec["estimate_error_m"])


def test_the_bundled_strategies_campaign_loads():
    from plume_common import resources

    c = load_campaign(resources.resolve("missions/campaign/strategies.yaml"))
    kinds = [f.mission.strategy.navigator.strategy for f in c.flights()[:2]]
    assert kinds == [Strategy.CROSSING_TIME, Strategy.INFOTAXIS]


def test_every_bundled_campaign_file_loads() -> None:
    files = sorted(p for p in (ROOT / "missions" / "campaign").glob("*.yaml") if "mission" not in p.stem)
    assert len(files) >= 10
    for p in files:
        assert load_campaign(p).flights(), p.name


def test_the_paired_strategy_files_fly_the_same_worlds_as_each_other_and_field_strategies() -> None:
    from plume_pilot.campaign.spec import scenario_yaml

    d = ROOT / "missions" / "campaign"
    ct = load_campaign(d / "field_strategies_paired_crossing_time.yaml").flights()
    it = load_campaign(d / "field_strategies_paired_infotaxis.yaml").flights()
    mixed = load_campaign(d / "field_strategies.yaml", seed=ct[0].seed).flights()
    assert len(ct) == len(it) == len(mixed) == 16
    for a, b, m in zip(ct, it, mixed, strict=True):
        assert a.seed == b.seed == m.seed and a.autopilot == b.autopilot == m.autopilot
        assert scenario_yaml(a.scenario) == scenario_yaml(b.scenario) == scenario_yaml(m.scenario)
        assert a.mission.strategy.navigator.strategy is Strategy.CROSSING_TIME
        assert b.mission.strategy.navigator.strategy is Strategy.INFOTAXIS
        # field_strategies flies one of the two on each world: the same mission as the paired file's.
        assert m.mission == (a.mission if m.cell["strategy"] == "crossing_time" else b.mission)
