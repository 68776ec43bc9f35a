"""``plume-pilot campaign``: the spec and its grid, the verdict, the ideal vehicle and the
upwind baseline, bad input, and a short campaign end to end (real pilot against SITL
subprocesses over loopback UDP, both flavours)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.campaign import load_campaign
from plume_pilot.campaign.flights import (
    IdealVehicle,
    fly_ideal,
    resolve_sitl_mode,
    source_estimate_ne,
    verdict,
)
from plume_pilot.campaign.run import run_campaign
from plume_pilot.campaign.spec import scenario_yaml
from plume_pilot.cli import main
from sim.sitl.autopilot import SitlAutopilot

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "demo.yaml"
SCENARIO = ROOT / "missions" / "sitl" / "demo.yaml"


def write_campaign(tmp_path: Path, grid: str, extra: str = "", name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(
        f"name: test\nmission: {MISSION}\nscenario: {SCENARIO}\ngrid:\n{grid}\nseed: 40\n"
        f"max_mission_time_s: 25\nsitl: {{mode: speed, speed: 10}}\n{extra}"
    )
    return p


# ------------------------------------------------------------------ the file and its grid
def test_flights_cycle_the_grid_cells_on_consecutive_seeds(tmp_path):
    grid = "  turbulence_intensity: [0.05, 0.3]\n  autopilot: [px4, ardupilot]\n  start_distance_m: [12]\n"
    c = load_campaign(write_campaign(tmp_path, grid), flights=6, seed=100)
    assert len(c.cells) == 4
    fl = c.flights()
    assert [f.seed for f in fl] == list(range(100, 106))
    assert [f.cell["turbulence_intensity"] for f in fl] == [0.05, 0.05, 0.3, 0.3, 0.05, 0.05]
    assert [f.autopilot for f in fl] == ["px4", "ardupilot", "px4", "ardupilot", "px4", "ardupilot"]
    f = fl[2]
    assert f.scenario.world.wind.turbulence_intensity == 0.3
    # Start moved along the plume axis (wind from the west: x is east), crosswind offset kept.
    assert f.scenario.vehicle_start_ned_m == pytest.approx([0.3, 12.0, 0.0])
    assert f.mission.max_mission_time_s == 25.0
    assert f.mission.sensor.threshold is not None  # filled from the flight's world


def test_sensor_factors_reach_the_scenario_and_survive_its_yaml(tmp_path):
    grid = "  odour_lag_s: [0.0, 1.5]\n  odour_noise: [0.2]\n  odour_rate_hz: [10]\n"
    c = load_campaign(write_campaign(tmp_path, grid), flights=2)
    f = c.flight(1)
    assert (f.scenario.sensors.odour_lag_s, f.scenario.sensors.odour_noise) == (1.5, 0.2)
    assert f.scenario.sensors.odour_rate_hz == 10.0
    p = tmp_path / "s.yaml"
    p.write_text(scenario_yaml(f.scenario))
    assert load_scenario(p) == f.scenario


def test_the_mission_is_told_the_sensor_lag_only_when_the_file_says_so(tmp_path):
    grid = "  odour_lag_s: [0.0, 1.5]\n"
    told = load_campaign(write_campaign(tmp_path, grid, "mission_knows_sensor_lag: true\n"), flights=2)
    assert [f.mission.sensor.lag_s for f in told.flights()] == [0.0, 1.5]
    untold = load_campaign(write_campaign(tmp_path, grid, name="u.yaml"), flights=2)
    assert [f.mission.sensor.lag_s for f in untold.flights()] == [0.0, 0.0]
    # The bundled lag campaign compensates.
    assert load_campaign(ROOT / "missions" / "campaign" / "sensor_lag.yaml").spec.mission_knows_sensor_lag


@pytest.mark.parametrize(
    ("grid", "extra", "key"),
    [
        ("  wind_speed: [1.0]\n", "", "grid.wind_speed"),
        ("  autopilot: [px4, inav]\n", "", "grid.autopilot[1]"),
        ("  turbulence_intensity: [0.1, -1]\n", "", "grid.turbulence_intensity[1]"),
        ("  odour_lag_s: [0.5, nope]\n", "", "grid.odour_lag_s[1]"),
        ("  odour_lag_s: []\n", "", "grid.odour_lag_s"),
        ("  start_distance_m: [0]\n", "", "grid.start_distance_m[0]"),
        ("  autopilot: [px4]\n", "flights: 0\n", "flights"),
        ("  autopilot: [px4]\n", "colour: red\n", "colour"),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path, grid, extra, key):
    p = write_campaign(tmp_path, grid, extra)
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert e.value.key == key
    assert str(p) in str(e.value)


def test_bad_sitl_mode_and_missing_mission_are_named(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(f"name: t\nmission: nowhere.yaml\nscenario: {SCENARIO}\ngrid: {{autopilot: [px4]}}\n")
    with pytest.raises(ConfigError, match="mission: no such file 'nowhere.yaml'"):
        load_campaign(p)
    p.write_text(f"name: t\nmission: {MISSION}\nscenario: {SCENARIO}\nsitl: {{mode: warp}}\n")
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert e.value.key == "sitl.mode"


def test_cli_bad_input_exits_2_naming_the_problem(tmp_path, capsys):
    good = write_campaign(tmp_path, "  autopilot: [px4]\n")
    bad = write_campaign(tmp_path, "  autopilot: [apm]\n", name="bad.yaml")
    out = str(tmp_path / "out")
    cases = [
        ([str(bad), "--out", out], "grid.autopilot[0]"),
        ([str(tmp_path / "absent.yaml"), "--out", out], "cannot read file"),
        ([str(good), "--out", out, "--flights", "0"], "--flights must be >= 1"),
        ([str(good), "--out", out, "--workers", "0"], "--workers must be >= 1"),
        ([str(good), "--out", out, "--seed", "-3"], "--seed must be >= 0"),
        ([str(good), "--out", out, "--resume"], "no campaign to resume here"),
    ]
    for argv, text in cases:
        assert main(["campaign", *argv]) == 2, argv
        assert text in capsys.readouterr().err


def test_auto_mode_is_lockstep():
    assert resolve_sitl_mode("auto") == "lockstep"
    assert resolve_sitl_mode("lockstep") == "lockstep"
    assert resolve_sitl_mode("speed") == "speed"


# ------------------------------------------------------------------ the verdict
def _summary(outcome: str, t_end: float = 10.0, estimate=None) -> dict:
    return {
        "outcome": outcome,
        "reason": "",
        "failsafes": [],
        "times_s": {"end": t_end},
        "source_estimate": estimate,
    }


def _states(xs_ys: list[tuple[float, float]]) -> list[dict]:
    return [{"t_s": float(i), "plume_xy_m": [x, y]} for i, (x, y) in enumerate(xs_ys)]


@pytest.mark.parametrize(
    ("outcome", "path", "arrival"),
    [
        ("arrived", [(5.0, 0.0), (1.0, 0.5), (3.0, 0.0)], "correct"),
        ("arrived", [(5.0, 0.0), (4.0, 0.5), (3.0, 0.0)], "false"),
        ("plume_lost", [(5.0, 0.0), (0.5, 0.2), (3.0, 0.0)], "missed"),
        ("max_time", [(5.0, 0.0), (4.0, 0.2)], "none"),
    ],
)
def test_arrival_classes(outcome, path, arrival):
    sc = load_scenario(SCENARIO)
    final = {"success": {"0.5": False, "1.0": False, "2.0": False}, "failsafes": ["guided_timeout"]}
    v = verdict(_summary(outcome), _states(path), final, sc, 2.0)
    assert v["arrival"] == arrival
    assert v["final_distance_m"] == pytest.approx(math.hypot(*path[-1]))
    assert v["failsafes"] == ["guided_timeout"]
    assert set(v["success"]) == {"0.5", "1", "2"}


def test_the_verdict_stops_at_the_end_of_the_search():
    sc = load_scenario(SCENARIO)
    # Within 2 m only after the search ended (e.g. a return-to-launch): not reached.
    v = verdict(_summary("arrived", t_end=1.0), _states([(5.0, 0.0), (4.0, 0.0), (0.1, 0.0)]), None, sc, 2.0)
    assert v["arrival"] == "false"
    assert v["final_distance_m"] == pytest.approx(4.0)


def test_source_estimate_in_any_form_or_absent():
    assert source_estimate_ne({"source_estimate": {"ned_m": [1.0, 2.0, -2.0]}}) == (1.0, 2.0)
    assert source_estimate_ne({"source_estimate": {"north_m": 3.0, "east_m": 4.0}}) == (3.0, 4.0)
    assert source_estimate_ne({"source_estimate": {"ned_m": None}}) is None
    assert source_estimate_ne({}) is None
    sc = load_scenario(SCENARIO)
    v = verdict(_summary("max_time"), _states([(1, 0)]), None, sc, 2.0)
    assert math.isnan(v["estimate_error_m"])


def test_the_estimate_error_carries_the_local_estimate_into_the_scenario_s_frame():
    # The pilot's estimate is in the autopilot's local NED, origin at the start (0.3, 15)
    # of the scenario's NED, where the source is at N 0, E 0: local (-0.3, -15) is the source.
    sc = load_scenario(SCENARIO)
    assert sc.local_origin == "home" and sc.vehicle_start_ned_m[:2] == [0.3, 15.0]
    for est, err in (((-0.3, -15.0), 0.0), ((2.7, -11.0), 5.0), ((3.0, 4.0), math.hypot(3.3, 19.0))):
        v = verdict(
            _summary("max_time", estimate={"north_m": est[0], "east_m": est[1]}),
            _states([(1, 0)]),
            None,
            sc,
            2.0,
        )
        assert v["estimate_error_m"] == pytest.approx(err, abs=1e-9), est
    # With the old frame (local_origin source) the local estimate is the scenario's already.
    old = dataclasses.replace(sc, local_origin="source")
    v = verdict(
        _summary("max_time", estimate={"north_m": 3.0, "east_m": 4.0}), _states([(1, 0)]), None, old, 2.0
    )
    assert v["estimate_error_m"] == pytest.approx(5.0)


# ------------------------------------------------------------------ the ideal vehicle
def test_the_ideal_vehicle_flies_in_the_sitl_s_world():
    sc = load_scenario(SCENARIO)
    ideal = IdealVehicle(sc, seed=9)
    ap = SitlAutopilot(sc, "px4", seed=9)
    while ap.t_s < 20.0 - 1e-9:
        ap.step()
    ideal.wait_until(20.0, timeout_s=1.0)
    assert ideal.t_s == pytest.approx(20.0)
    assert ap.world.plume.t_s == pytest.approx(ideal.world.plume.t_s)
    assert np.array_equal(ap.world.plume.xy, ideal.world.plume.xy)  # the same puffs, exactly


def test_the_ideal_vehicle_reports_positions_in_the_sitl_s_local_frame():
    # As LOCAL_POSITION_NED: origin at the start; its truth stays in the scenario's NED.
    sc = load_scenario(SCENARIO)
    ideal = IdealVehicle(sc, seed=9)
    ideal.wait_until(1.0, timeout_s=1.0)
    assert ideal.telemetry().position_ned_m == pytest.approx((0.0, 0.0, 0.0))
    assert ideal.states[-1]["ned_m"] == pytest.approx(sc.vehicle_start_ned_m)
    x, y = ideal.world.frame.to_plume(*sc.vehicle_start_ned_m[:2])
    assert ideal.states[-1]["plume_xy_m"] == pytest.approx([x, y])
    old = IdealVehicle(dataclasses.replace(sc, local_origin="source"), seed=9)
    old.wait_until(1.0, timeout_s=1.0)
    assert old.telemetry().position_ned_m == pytest.approx(tuple(sc.vehicle_start_ned_m))


def test_ideal_flights_are_deterministic_and_judged(tmp_path):
    c = load_campaign(write_campaign(tmp_path, "  autopilot: [px4]\n  turbulence_intensity: [0.15]\n"))
    f = c.flight(0)
    a, b = fly_ideal(f, 2.0), fly_ideal(f, 2.0)
    a.pop("wall_s"), b.pop("wall_s")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["how"] == "mission"
    up = fly_ideal(f, 2.0, upwind=True)
    assert up["how"] == "navigator strategy"  # the navigator's own Strategy.UPWIND
    assert a["search_end_s"] <= 25.0 + 0.2  # the campaign's cap on mission time


def test_the_ideal_vehicle_never_compensates_a_lag_it_does_not_have(tmp_path):
    # Its reading is the concentration itself: undoing a lag there would only amplify steps.
    grid = "  odour_lag_s: [1.0]\n  turbulence_intensity: [0.15]\n"
    c = load_campaign(write_campaign(tmp_path, grid, "mission_knows_sensor_lag: true\n"))
    f = c.flight(0)
    assert f.mission.sensor.lag_s == 1.0
    plain = load_campaign(write_campaign(tmp_path, grid, name="p.yaml")).flight(0)
    a, b = fly_ideal(f, 2.0), fly_ideal(plain, 2.0)
    a.pop("wall_s"), b.pop("wall_s")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


# ------------------------------------------------------------------ end to end
def test_short_campaign_end_to_end_both_flavours(tmp_path, capsys):
    p = write_campaign(tmp_path, "  autopilot: [px4, ardupilot]\n  odour_lag_s: [0.5]\n")
    out = tmp_path / "out"
    # Lockstep, so a loaded machine cannot change the flights (free-running is flown by
    # test_field_pilot's short field campaign).
    assert main(["campaign", str(p), "--out", str(out), "--flights", "2", "--sitl-mode", "lockstep"]) == 0
    err = capsys.readouterr().err
    assert err.count("] flight ") == 2  # a progress line per flight
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [r["autopilot"] for r in rows] == ["px4", "ardupilot"]
    assert [r["seed"] for r in rows] == ["40", "41"]
    for r in rows:
        assert r["sitl_mode"] == "lockstep"
        assert r["outcome"] and r["arrival"] in ("correct", "false", "missed", "none")
        assert float(r["closest_approach_m"]) >= 0 and float(r["final_distance_m"]) >= 0
        assert float(r["sim_s"]) > 20.0  # it flew
        assert r["lockstep_idle_steps"] == "0"  # the SITL never ran on without the pilot
        assert float(r["setpoint_mean_hz"]) > 10.0
        assert r["ideal_outcome"] and r["upwind_outcome"] and r["error"] == ""
        assert {"success_0.5", "success_2", "ideal_success_2", "upwind_success_2"} <= set(r)
    s = json.loads((out / "summary.json").read_text())
    assert s["flights"] == 2
    assert set(s["arrival"]) == {"correct", "false", "missed", "none"}
    assert sum(s["arrival"].values()) == 2
    assert {"median", "p90"} <= set(s["final_distance_m"]) and {"median", "p90"} <= set(s["estimate_error_m"])
    assert set(s["success"]) == set(s["ideal_success"]) == {"0.5", "1", "2"}
    for key in ("full_minus_ideal", "full_minus_upwind"):
        assert set(s[key]) == {"0.5", "1", "2"} and all(d["flights"] == 2 for d in s[key].values())
    assert "full loop - ideal" in (out / "summary.md").read_text()
    assert s["lockstep_idle_flights"] == 0
    assert [g["value"] for g in s["by"]["autopilot"]] == ["px4", "ardupilot"]
    for name in ("summary.md", "outcome_map.png", "errors.png"):
        assert (out / name).stat().st_size > 0
    # The console ends with the headline: arrival classes, success beside the baseline with
    # intervals, the paired difference, and every file (the figures too).
    tail = err[err.index(f"done: {out}\n") :]
    a = s["arrival"]
    assert f"{a['correct']} correct, {a['false']} false, {a['missed']} missed, {a['none']} none, of 2" in tail
    lo, hi = s["success_ci95"]["2"]
    assert f"success r=2 m: full loop {s['success']['2']:.2f} [{lo:.2f}, {hi:.2f}], straight upwind" in tail
    assert f"full loop - upwind {s['full_minus_upwind']['2']['difference']:+.2f} [" in tail
    assert tail.rstrip().endswith("files: summary.md, summary.json, flights.csv, errors.png, outcome_map.png")
    for i, ap in enumerate(("px4", "ardupilot")):
        d = out / "flights" / f"f{i:04d}"
        assert json.loads((d / "summary.json").read_text())["autopilot"] == ap
        assert "odour_lag_s: 0.5" in (d / "scenario.yaml").read_text()
        assert (d / "truth.jsonl").stat().st_size > 0
        # The pilot's event lines as `plume-pilot fly` prints them, its END line among them.
        events = (d / "events.log").read_text().splitlines()
        assert "connected: " in events[0] and any(" END " in e for e in events)


def test_resume_flies_only_the_missing_flights(tmp_path):
    c = load_campaign(write_campaign(tmp_path, "  autopilot: [px4]\n", "ideal: false\n"), flights=2)
    out = tmp_path / "out"
    run_campaign(c, out, stop_after_flights=1, stream=io.StringIO())
    assert not (out / "summary.json").exists()
    kept = (out / "parts" / "f0000.json").read_bytes()
    assert len(list(csv.DictReader((out / "flights.csv").open()))) == 1
    # A different campaign in the same directory is refused.
    other = load_campaign(
        write_campaign(tmp_path, "  autopilot: [px4]\n", "ideal: false\n"), flights=2, seed=1
    )
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(other, out, resume=True)
    run_campaign(c, out, resume=True, stream=io.StringIO())
    assert (out / "parts" / "f0000.json").read_bytes() == kept
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [r["flight"] for r in rows] == ["0", "1"]
    assert rows[0]["ideal_outcome"] == ""  # ideal: false
    assert json.loads((out / "summary.json").read_text())["flights"] == 2


@pytest.mark.parametrize("name", ["demo", "demo_seeds", "sensor_lag", "wind_sources", "field"])
def test_bundled_campaign_files_load(name: str) -> None:
    """Every campaign file the README runs loads, and its mission and scenario resolve."""
    from plume_common import resources

    c = load_campaign(resources.resolve(f"missions/campaign/{name}.yaml"))
    assert c.n_flights >= 1 and c.mission_path.exists() and c.scenario_path.exists()
    assert len(c.flights()) == c.n_flights


def _rec(full_ok: bool, ideal_ok: bool) -> dict:
    return {"full": {"success": {"0.5": full_ok}}, "ideal": {"success": {"0.5": ideal_ok}}}


def test_paired_difference_and_its_interval():
    from plume_pilot.campaign.report import paired_difference

    same = paired_difference([_rec(i % 2 == 0, i % 2 == 0) for i in range(40)], "ideal", [0.5])["0.5"]
    assert same["difference"] == 0.0 and same["ci95"] == [0.0, 0.0] and same["flights"] == 40
    # Full loop succeeds everywhere, the ideal vehicle on half the worlds: +0.5, clear of 0.
    d = paired_difference([_rec(True, i % 2 == 0) for i in range(40)], "ideal", [0.5])["0.5"]
    assert d["difference"] == 0.5 and 0.3 < d["ci95"][0] < 0.5 < d["ci95"][1] < 0.7
    # Flights without the kind (ideal: false) give no difference rather than a wrong one.
    none = paired_difference([{"full": {"success": {"0.5": True}}}], "ideal", [0.5])["0.5"]
    assert none == {"difference": None, "ci95": None, "flights": 0}


def test_the_sitl_front_end_exits_when_its_worker_is_already_gone():
    """A worker killed while starting its SITL never arms the child's death signal: the
    child must notice that its parent is not the worker that started it, and not fly."""
    import subprocess
    import sys

    from plume_pilot.campaign.flights import _SITL_FRONT_END

    def run(parent_pid: int) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-c", _SITL_FRONT_END, str(parent_pid), "--help"]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)

    gone = run(os.getpid() + 1_000_000)  # no such parent
    assert gone.returncode == 1 and "usage" not in gone.stdout
    ours = run(os.getpid())
    assert ours.returncode == 0 and "usage" in ours.stdout
