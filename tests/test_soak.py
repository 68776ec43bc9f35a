"""The robustness soak (plume_pilot.bench.soak), small: every phase on short lockstep
flights, with the same figures the full soak reports (``plume-pilot bench --soak``), and
proof that its checks can fail: a valid forged command does change the flight."""

from __future__ import annotations

import csv
import json

from plume_common import resources
from plume_pilot.bench.soak import (
    PILOT_ID,
    Injector,
    SoakConfig,
    _mission,
    _same_flight,
    fly_lockstep,
    run_soak,
    unsigned_commands,
)


def test_small_soak_reaches_every_figure(tmp_path):
    cfg = SoakConfig(frames=1500, flights=2, unsigned=120, max_mission_time_s=12.0, seed=7)
    lines: list[str] = []
    res = run_soak(cfg, tmp_path, progress=lines.append)
    assert res["ok"], json.dumps(res, indent=1)
    junk = res["junk"]
    assert junk["frames_sent"] >= 1500
    for row in junk["per_autopilot"]:
        assert row["junk_to_sitl"] > 0 and row["junk_to_pilot"] > 0
        assert all(n > 0 for n in row["junk_by_kind"].values()) and len(row["junk_by_kind"]) == 5
        assert row["valid_frames_lost_at_pilot"] == 0 and row["valid_frames_lost_at_sitl"] == 0
        assert row["outcome_unchanged"] and not row["crash"]
        # The same valid frames arrived with and without junk, but for the answers PX4 gives to
        # any SET_GPS_GLOBAL_ORIGIN (answered, not obeyed); the junk was seen and dropped.
        clean, with_junk = row["pilot_frames_clean_vs_junk"]
        assert clean > 100 and clean <= with_junk <= clean + row["pilot_frames_answering_junk_max"]
        assert row["dropped_by_pilot"] > 0 and row["dropped_by_sitl"] > 0
    assert res["flights"]["with_uninjected_failsafe_or_fault"] == []
    for row in res["signing"]["per_autopilot"]:
        assert row["unsigned_sent"] > 0 and row["rejected"] == row["unsigned_sent"]
        assert row["same_flight_as_unsigned"]
    # Written as it went: a line per phase, the JSON, a CSV row per flight.
    assert [ln.split(":")[1].strip() for ln in lines if ln.count(":") >= 2][-3:] == [
        "junk",
        "flights",
        "signing",
    ]
    assert json.loads((tmp_path / "soak.json").read_text())["ok"] is True
    rows = list(csv.DictReader((tmp_path / "flights.csv").open()))
    assert [r["phase"] for r in rows] == [
        "clean",
        "junk",
        "clean",
        "junk",
        "flights",
        "flights",
        "signing",
        "signing",
    ]


def test_the_flight_check_sees_a_flight_changed_by_forged_valid_commands(tmp_path):
    # Without signing, a valid command in the pilot's name is obeyed: the same seeded flight
    # is no longer the same flight, and the soak's comparison must say so.
    cfg = SoakConfig(max_mission_time_s=12.0)
    scenario = resources.demo_scenario()
    mission = _mission(cfg, scenario)

    def forged(port, vehicle):
        inj = Injector(20.0)
        inj.add(port, unsigned_commands(PILOT_ID, 1))
        return inj

    clean = fly_lockstep(mission, scenario, tmp_path / "a", autopilot="px4", seed=3)
    again = fly_lockstep(mission, scenario, tmp_path / "b", autopilot="px4", seed=3)
    hit = fly_lockstep(mission, scenario, tmp_path / "c", autopilot="px4", seed=3, junk=forged)
    assert _same_flight(clean, again)  # lockstep: the same seed is the same flight
    assert hit["injector"].sent[0] > 50
    assert not _same_flight(clean, hit)
