"""The field pilot: the plume-finding sweep (geometry, ends at the first detection, the
baseline flies the same one), the near-source rules' engagement, and the field grid keys."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plume_pilot.mission import (
    Arrival,
    ArrivalPhase,
    ArrivalRule,
    CrosswindSweep,
    LostAction,
    MissionRunner,
    SweepConfig,
    leg_length_m,
    mission_from_dict,
    sweep_waypoint,
)
from plume_pilot.mission.sweep import bounded_advance_m
from plume_pilot.navigation import Strategy
from plume_pilot.vehicle.fake import FakeVehicle

WIND = (0.0, 1.0)  # air moving east: downwind is east, upwind west, "left of downwind" north
DOWN = (0.0, 1.0)


# ------------------------------------------------------------------ sweep geometry (pure)
def test_sweep_waypoints_alternate_sides_and_advance_upwind():
    cfg = SweepConfig(width_m=10.0, leg_upwind_m=2.0, speed_m_s=1.0)
    assert [sweep_waypoint(cfg, k) for k in range(4)] == [(5.0, 2.0), (-5.0, 4.0), (5.0, 6.0), (-5.0, 8.0)]
    assert leg_length_m(cfg, 0) == pytest.approx(math.hypot(5.0, 2.0))
    assert leg_length_m(cfg, 1) == pytest.approx(math.hypot(10.0, 2.0))


def _fly_sweep(cfg, origin=(3.0, 40.0), t_end_s=120.0, dt_s=0.1):
    """Integrate the sweep's commands exactly (a vehicle that flies them)."""
    sw = CrosswindSweep(cfg, origin, 0.0)
    pos, path, legs = list(origin), [], []
    t = 0.0
    while t < t_end_s:
        v = sw.velocity(t, (pos[0], pos[1]), DOWN)
        assert math.hypot(*v) <= cfg.speed_m_s + 1e-9
        pos[0] += v[0] * dt_s
        pos[1] += v[1] * dt_s
        t += dt_s
        path.append((pos[0] - origin[0], pos[1] - origin[1]))
        legs.append(sw.leg)
    return np.array(path), np.array(legs)


def test_the_sweep_zigzags_across_the_wind_and_advances_upwind_each_leg():
    cfg = SweepConfig(width_m=10.0, leg_upwind_m=2.0, speed_m_s=1.0)
    path, legs = _fly_sweep(cfg)
    north, east = path[:, 0], path[:, 1]  # crosswind (left of downwind: north), along the wind
    # Stays within the width, reaching both sides.
    assert north.max() == pytest.approx(5.0, abs=0.35) and north.min() == pytest.approx(-5.0, abs=0.35)
    # Each leg ends at its waypoint: crosswind side and upwind advance.
    for k in range(4):
        at_end = path[np.nonzero(legs == k)[0][-1]]
        c, up = sweep_waypoint(cfg, k)
        assert at_end[0] == pytest.approx(c, abs=0.35) and -at_end[1] == pytest.approx(up, abs=0.35)
    # Never downwind of the start, and ever further upwind.
    assert east.max() <= 1e-9
    assert np.all(np.diff(east) <= 1e-9)


def test_a_downwind_sweep_advances_downwind():
    cfg = SweepConfig(width_m=10.0, leg_upwind_m=2.0, speed_m_s=1.0)
    assert [sweep_waypoint(cfg, k, upwind=False) for k in range(2)] == [(5.0, -2.0), (-5.0, -4.0)]
    sw = CrosswindSweep(cfg, (0.0, 0.0), 0.0, upwind=False)
    assert sw.target_ne_m(DOWN) == pytest.approx((5.0, 2.0))  # north (left), 2 m east (downwind)


def test_a_leg_the_vehicle_cannot_finish_times_out():
    cfg = SweepConfig(width_m=10.0, leg_upwind_m=2.0, speed_m_s=1.0)
    sw = CrosswindSweep(cfg, (0.0, 0.0), 0.0)
    stuck = (0.0, 0.0)  # never moves (a fence, a headwind)
    sw.velocity(0.0, stuck, DOWN)
    limit_s = 2 * leg_length_m(cfg, 0) / cfg.speed_m_s
    sw.velocity(limit_s - 0.1, stuck, DOWN)
    assert sw.leg == 0
    sw.velocity(limit_s, stuck, DOWN)
    assert sw.leg == 1


def test_no_sweep_without_a_mean_wind():
    sw = CrosswindSweep(SweepConfig(), (0.0, 0.0), 0.0)
    assert sw.velocity(1.0, (0.0, 0.0), None) == (0.0, 0.0)


def test_bad_sweep_values_are_refused_naming_the_key():
    with pytest.raises(Exception, match="search.sweep.width_m"):
        mission_from_dict({"search": {"sweep": {"width_m": -1}}}, "m.yaml")
    with pytest.raises(Exception, match="arrival.near_level"):
        mission_from_dict({"arrival": {"near_level": 0}}, "m.yaml")
    with pytest.raises(Exception, match="arrival.far_leash_m"):
        mission_from_dict({"arrival": {"far_leash_m": -2}}, "m.yaml")


# ------------------------------------------------------------------ sweep in the mission
class Strip:
    """Odour in a strip north of ``north_m`` (a plume lying beside the start)."""

    def __init__(self, north_m: float) -> None:
        self.north_m = north_m

    def __call__(self, t, ned):
        return 10.0 if ned[0] >= self.north_m else 0.0


def _mission(strategy="crossing_time", sweep=True):
    d = {
        "sensor": {"threshold": 1.0},
        "strategy": {"navigator": {"strategy": strategy, "ground_speed_m_s": 0.5}},
        "arrival": {"odour_level": 5.0, "near_level": 50.0},
        "max_mission_time_s": 60,
    }
    if sweep:
        d["search"] = {"sweep": {"width_m": 10.0, "leg_upwind_m": 2.0, "speed_m_s": 1.0}}
    return mission_from_dict(d, "test")


def _fly(m, odour):
    samples = []
    v = FakeVehicle(odour, lambda t, ned: WIND, start_ned_m=(0.0, 0.0, 0.0), velocity_tau_s=0.05)
    r = MissionRunner(m, v, on_sample=samples.append, on_event=lambda t, s: None)
    r.run()
    return r, samples


def test_the_mission_sweeps_until_the_first_detection_then_the_navigator_flies():
    r, samples = _fly(_mission(), Strip(3.0))
    sweep = [s for s in samples if s.phase == "SWEEP"]
    assert sweep, "the search begins with the sweep"
    # The sweep flew crosswind (north) towards its first waypoint and upwind (west).
    assert sweep[-1].north_m > 2.0 and sweep[-1].east_m < 0.0
    t_first = r.t_first_detection_s
    assert t_first is not None
    assert all(s.t_s <= t_first for s in sweep)
    after = [s for s in samples if s.t_s > t_first and s.phase in ("SEARCH", "SWEEP")]
    assert after and all(s.phase == "SEARCH" for s in after)  # never sweeps again


def test_without_a_sweep_the_vehicle_waits_for_odour():
    r, samples = _fly(_mission(sweep=False), Strip(3.0))
    assert r.t_first_detection_s is None
    search = [s for s in samples if s.phase == "SEARCH"]
    assert search and max(abs(s.north_m) for s in search) < 0.05


def test_the_straight_upwind_baseline_flies_the_same_sweep():
    a, sa = _fly(_mission(), Strip(3.0))
    b, sb = _fly(_mission("upwind"), Strip(3.0))
    assert b.navigator.params.strategy is Strategy.UPWIND
    assert a.t_first_detection_s == b.t_first_detection_s is not None
    before = [
        (s.t_s, s.north_m, s.east_m, s.cmd_n_m_s, s.cmd_e_m_s) for s in sa if s.t_s <= a.t_first_detection_s
    ]
    assert before == [
        (s.t_s, s.north_m, s.east_m, s.cmd_n_m_s, s.cmd_e_m_s) for s in sb if s.t_s <= b.t_first_detection_s
    ]


def test_a_lost_plume_is_swept_for_again_with_the_sweep_action():
    def odour(t, ned):  # a strip north of the start, later one south of it
        return 10.0 if (ned[0] >= 3.0 and t < 15.0) or (ned[0] <= -0.5 and t > 30.0) else 0.0

    m = _mission()
    m = dataclasses.replace(
        m, plume_lost=dataclasses.replace(m.plume_lost, after_s=8.0, action=LostAction.SWEEP)
    )
    r, samples = _fly(m, odour)
    phases = [s.phase for s in samples if s.phase in ("SEARCH", "SWEEP")]
    runs = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert runs[:4] == ["SWEEP", "SEARCH", "SWEEP", "SEARCH"]
    assert "plume_lost" in r.failsafes
    # The new sweep, begun where the plume was lost, found the strip south of the start.
    again = [s for s in samples if s.phase == "SWEEP" and s.t_s > r.t_first_detection_s]
    assert again[0].north_m > 2.5
    # From the newest detection of the first strip (t < 15 s), not from where the vehicle
    # had surged on to, upwind of it.
    last = [s for s in samples if s.detected and s.t_s < 15.0][-1]
    assert r.plume.sweep.origin_ne_m == pytest.approx((last.north_m, last.east_m), abs=0.1)
    assert again[0].east_m < last.east_m - 2.0
    assert r.plume.sweep.upwind  # no reading >= near_level: the source is not known near
    assert r.t_last_detection_s > 30.0 and r.peak_odour_ned_m is not None


def test_a_plume_lost_near_the_source_is_swept_for_downwind():
    def odour(t, ned):  # strong odour in a strip north of the start, only at first
        return 100.0 if ned[0] >= 3.0 and t < 15.0 else 0.0

    m = _mission()
    m = dataclasses.replace(
        m, plume_lost=dataclasses.replace(m.plume_lost, after_s=8.0, action=LostAction.SWEEP)
    )
    r, samples = _fly(m, odour)
    assert r.arrival.engaged(r.t_last_detection_s)
    assert r.plume.sweep is not None and not r.plume.sweep.upwind
    last = [s for s in samples if s.detected][-1]
    later = [s for s in samples if s.phase == "SWEEP" and s.t_s > last.t_s]
    assert later and later[-1].east_m > last.east_m + 2.0  # it swept on downwind


def test_the_far_leash_stops_a_cast_drifting_upwind_of_weak_odour():
    def odour(t, ned):  # weak odour (below near_level) in a strip north of the start, at first
        return 10.0 if ned[0] >= 3.0 and t < 15.0 else 0.0

    reach = {}
    for far in (None, 1.5):
        m = _mission()
        m = dataclasses.replace(m, arrival=dataclasses.replace(m.arrival, far_leash_m=far))
        r, samples = _fly(m, odour)
        assert not r.arrival.engaged(r.t_last_detection_s)
        last = [s for s in samples if s.detected][-1]
        track = [s for s in samples if s.phase == "SEARCH" and s.t_s > last.t_s]
        reach[far] = last.east_m - min(s.east_m for s in track)  # upwind (west) of it, m
    assert reach[None] > 3.0  # the casts drift on upwind
    assert reach[1.5] == pytest.approx(1.5, abs=0.3)  # cut at the leash (the lag's overshoot)


def test_a_bounded_sweep_turns_round_at_its_bounds():
    # Upwind 2 m a leg, stopping at 5 m upwind and 6 m downwind of the origin for one leg.
    assert [bounded_advance_m(2.0, k, True, 5.0, 6.0) for k in range(12)] == [
        2.0, 4.0, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -6.0, -4.0, -2.0, 0.0,
    ]  # fmt: skip
    assert [bounded_advance_m(2.0, k, False, 5.0, 3.0) for k in range(6)] == [-2.0, -3.0, -1.0, 1.0, 3.0, 5.0]
    # No bound on one side: it advances for good there, as the unbounded sweep does.
    cfg = SweepConfig(width_m=10.0, leg_upwind_m=2.0)
    sw = CrosswindSweep(cfg, (0.0, 0.0), 0.0, downwind_max_m=4.0)
    for k in range(6):
        sw.leg = k
        assert sw.advance_m() == sweep_waypoint(cfg, k)[1]


def test_the_plume_lost_sweep_turns_back_downwind_past_the_most_upwind_detection():
    def odour(t, ned):  # a strip north of the start, only at first: nothing to find again
        return 10.0 if ned[0] >= 3.0 and t < 15.0 else 0.0

    m = _mission()
    pl = dataclasses.replace(
        m.plume_lost,
        after_s=8.0,
        action=LostAction.SWEEP,
        sweep_upwind_limit_m=3.0,
        sweep_downwind_limit_m=4.0,
    )
    m = dataclasses.replace(m, plume_lost=pl, max_mission_time_s=300.0)
    r, samples = _fly(m, odour)
    det = [s for s in samples if s.detected]
    most_upwind_east = min(s.east_m for s in det)  # the wind blows east: upwind is west
    # The vehicle surged on upwind of the strip before the plume was declared lost: the sweep
    # brings it back within the bound in its first legs.
    t_lost = det[-1].t_s + 8.0
    later = [s for s in samples if s.phase == "SWEEP" and s.t_s > t_lost + 20.0]
    assert r.plume.sweep.origin_ne_m == pytest.approx((det[-1].north_m, det[-1].east_m), abs=0.1)
    # Never more than the bound (and the waypoint tolerance) upwind of the most upwind detection...
    assert min(s.east_m for s in later) >= most_upwind_east - 3.0 - 0.35
    # ...it reached that bound, then swept back downwind to 4 m beyond the newest detection.
    assert min(s.east_m for s in later) <= most_upwind_east - 3.0 + 0.35
    assert max(s.east_m for s in later) == pytest.approx(det[-1].east_m + 4.0, abs=0.35)
    # The unbounded sweep flies on upwind instead.
    m2 = dataclasses.replace(m, plume_lost=dataclasses.replace(pl, sweep_upwind_limit_m=None))
    _, s2 = _fly(m2, odour)
    assert min(s.east_m for s in s2) < most_upwind_east - 10.0


def test_bad_sweep_limits_are_refused_naming_the_key():
    with pytest.raises(Exception, match="plume_lost.sweep_upwind_limit_m"):
        mission_from_dict({"plume_lost": {"sweep_upwind_limit_m": -1}}, "m.yaml")
    with pytest.raises(Exception, match="plume_lost.sweep_downwind_limit_m"):
        mission_from_dict({"plume_lost": {"sweep_downwind_limit_m": "far"}}, "m.yaml")


def test_the_sweep_action_needs_a_sweep():
    with pytest.raises(Exception, match="plume_lost.action: sweep needs search.sweep"):
        mission_from_dict({"plume_lost": {"action": "sweep"}}, "m.yaml")


# ------------------------------------------------------------------ near-source engagement
def _rule(near_level):
    cfg = Arrival(odour_level=5.0, max_upwind_of_last_detection_m=2.0, lost_s=5.0, near_level=near_level)
    r = ArrivalRule(cfg)
    r.step(0.0, (0.0, 10.0), (0.0, 0.0), WIND)  # the mean wind known
    return r


def test_weak_readings_leave_the_near_source_rules_off():
    r = _rule(near_level=50.0)
    r.on_detection(1.0, (0.0, 10.0), 20.0)  # a reading >= odour_level but < near_level
    assert not r.engaged(1.0)
    # 5 m upwind of the newest detection, 30 s later: no leash, no return; the command stands.
    v = r.step(31.0, (0.0, 5.0), (0.0, -0.5), WIND)
    assert v == (0.0, -0.5) and r.phase is ArrivalPhase.TRACK and not r.leashed


def test_a_strong_reading_engages_the_leash_and_the_return():
    r = _rule(near_level=50.0)
    r.on_detection(1.0, (0.0, 10.0), 60.0)
    assert r.engaged(1.0)
    v = r.step(2.0, (0.0, 7.5), (0.0, -0.5), WIND)  # 2.5 m upwind: leashed, returning
    assert r.phase is ArrivalPhase.RETURN and v[1] > 0


def test_the_rules_disengage_near_hold_s_after_the_newest_strong_reading():
    cfg = Arrival(odour_level=5.0, max_upwind_of_last_detection_m=2.0, near_level=50.0, near_hold_s=20.0)
    r = ArrivalRule(cfg)
    r.step(0.0, (0.0, 10.0), (0.0, 0.0), WIND)
    r.on_detection(1.0, (0.0, 10.0), 60.0)
    r.on_detection(15.0, (0.0, 9.0), 3.0)  # weak readings do not renew it
    assert r.engaged(21.0) and not r.engaged(21.1)
    # Disengaged, 5 m upwind of the newest detection: the navigator's command stands.
    assert r.step(22.0, (0.0, 4.0), (0.0, -0.5), WIND) == (0.0, -0.5)
    assert r.phase is ArrivalPhase.TRACK
    r.on_detection(23.0, (0.0, 4.0), 80.0)
    assert r.engaged(40.0)


def _confirmations(confirm_level, readings):
    """Upwind exits at the same edge, the first episode strong, then re-entries with these
    readings: the confirmations counted."""
    cfg = Arrival(
        odour_level=5.0,
        max_upwind_of_last_detection_m=2.0,
        return_m=1.0,
        min_reentries=5,
        confirm_level=confirm_level,
    )
    r = ArrivalRule(cfg)
    t = 0.0
    r.step(t, (0.0, 10.0), (0.0, 0.0), WIND)
    for reading in [100.0, *readings]:
        t += 1.0
        r.on_detection(t, (0.0, 10.0), reading)  # a re-entry (after the first) at the edge
        t += 1.0
        r.step(t, (0.0, 7.5), (0.0, -0.5), WIND)  # 2.5 m upwind: the leash, an upwind exit
        assert r.phase is ArrivalPhase.RETURN
    return r.confirmations


def test_only_strong_re_entries_confirm_the_edge_with_confirm_level():
    assert _confirmations(None, [1.0, 1.0, 1.0]) == 3
    assert _confirmations(50.0, [60.0, 60.0]) == 2
    assert _confirmations(50.0, [60.0, 1.0]) == 0  # a weak one starts the count again
    assert _confirmations(50.0, [60.0, 1.0, 70.0]) == 1


def test_without_near_level_the_rules_engage_at_the_first_detection():
    r = _rule(near_level=None)
    assert r.engaged(0.0)
    r.on_detection(1.0, (0.0, 10.0), 1.0)
    r.step(2.0, (0.0, 7.5), (0.0, -0.5), WIND)
    assert r.phase is ArrivalPhase.RETURN


def test_the_field_mission_is_the_demo_mission_plus_the_sweep_the_gate_and_the_pass():
    from plume_common import resources
    from plume_pilot.mission import load_mission

    demo = load_mission(resources.resolve("missions/demo.yaml"))
    field = load_mission(resources.resolve("missions/field.yaml"))
    assert field.search.sweep is not None and field.arrival.near_level is not None
    plain = dataclasses.replace(
        field.arrival,
        near_level=None,
        far_leash_m=None,
        confirm_level=None,
        dwell_s=None,
        confirm_pass_width_m=None,
        withdraw_m=None,
    )
    assert dataclasses.replace(plain, dwell_m=demo.arrival.dwell_m, dwell_level=None) == demo.arrival
    assert demo.arrival.dwell_s is None  # the demo mission declares as it always did
    assert demo.arrival.confirm_pass_width_m is None and demo.arrival.withdraw_m is None
    assert demo.arrival.far_leash_m is None


# ------------------------------------------------------------------ the field grid keys
def _campaign(tmp_path, grid: str, name: str = "c.yaml"):
    from plume_common import resources

    p = tmp_path / name
    p.write_text(
        f"name: t\nmission: {resources.resolve('missions/field.yaml')}\n"
        f"scenario: {resources.resolve('missions/sitl/field.yaml')}\ngrid:\n{grid}\nseed: 7\n"
    )
    return p


def test_start_crosswind_and_cast_reach_the_world_and_the_mission(tmp_path):
    from plume_pilot.campaign import load_campaign
    from plume_pilot.navigation import CastVariant

    grid = "  start_distance_m: [25]\n  start_crosswind_m: [-8, 8]\n  cast: [paper, expanding]\n"
    c = load_campaign(_campaign(tmp_path, grid), flights=4)
    fl = c.flights()
    # Wind from the west: plume x is east, y (left of downwind) is north.
    assert [f.scenario.vehicle_start_ned_m for f in fl] == [
        pytest.approx([-8.0, 25.0, 0.0]),
        pytest.approx([-8.0, 25.0, 0.0]),
        pytest.approx([8.0, 25.0, 0.0]),
        pytest.approx([8.0, 25.0, 0.0]),
    ]
    assert [f.mission.strategy.navigator.cast for f in fl] == [
        CastVariant.PAPER,
        CastVariant.EXPANDING,
    ] * 2
    assert fl[0].mission.search == c.mission.search  # the rest of the mission is the file's
    # The crosswind offset keeps the distance downwind, and the distance keeps the offset.
    c2 = load_campaign(_campaign(tmp_path, "  start_crosswind_m: [3]\n  start_distance_m: [33]\n", "d.yaml"))
    assert c2.flight(0).scenario.vehicle_start_ned_m == pytest.approx([3.0, 33.0, 0.0])


@pytest.mark.parametrize(
    ("grid", "key", "reason"),
    [
        ("  cast: [paper, spiral]\n", "grid.cast[1]", "must be one of"),
        ("  cast: [1.0]\n", "grid.cast[0]", "must be one of"),
        ("  start_crosswind_m: [nope]\n", "grid.start_crosswind_m[0]", "finite number"),
        ("  start_crosswind_m: [.nan]\n", "grid.start_crosswind_m[0]", "finite number"),
        ("  start_crosswind_m: []\n", "grid.start_crosswind_m", "non-empty"),
    ],
)
def test_bad_field_grid_values_exit_2_naming_file_key_and_reason(tmp_path, capsys, grid, key, reason):
    from plume_pilot.cli import main

    p = _campaign(tmp_path, grid)
    assert main(["campaign", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and key in err and reason in err


def test_short_field_campaign_end_to_end(tmp_path, capsys):
    """The bundled field campaign, two flights capped at 70 s (the field mission first waits
    47 s for the wind estimate to settle): the structure only."""
    import csv
    import json

    from plume_common import resources
    from plume_pilot.cli import main

    src = resources.resolve("missions/campaign/field.yaml")
    text = src.read_text().replace("mission: ../field.yaml", f"mission: {src.parent.parent / 'field.yaml'}")
    text = text.replace(
        "scenario: ../sitl/field.yaml", f"scenario: {src.parent.parent / 'sitl' / 'field.yaml'}"
    )
    p = tmp_path / "field.yaml"
    p.write_text(text + "max_mission_time_s: 70\n")
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), "--flights", "2", "--sitl-mode", "speed"]) == 0
    assert capsys.readouterr().err.count("] flight ") == 2
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [r["cast"] for r in rows] == ["paper", "centred"]
    assert [r["start_crosswind_m"] for r in rows] == ["10.0", "10.0"]
    for i, r in enumerate(rows):
        assert r["arrival"] in ("correct", "false", "missed", "none")
        assert r["ideal_outcome"] and r["upwind_outcome"] and r["error"] == ""
        # The straight-upwind baseline through the full loop: its own SITL flight and logs.
        assert r["upwind_sitl_outcome"] and r["upwind_sitl_arrival"] in ("correct", "false", "missed", "none")
        up = list(csv.DictReader((out / "flights" / f"f{i:04d}" / "upwind" / "trajectory.csv").open()))
        assert {t["nav_phase"] for t in up} <= {"WAIT", "IN_PUFF", "SURGE"}  # never casts
        assert float(r["sim_s"]) > 30.0
        traj = list(csv.DictReader((out / "flights" / f"f{i:04d}" / "trajectory.csv").open()))
        phases = [t["phase"] for t in traj]
        # It waited for the wind estimate, then (outside the plume) swept.
        assert "WIND_HOLD" in phases and "SWEEP" in phases
        assert phases.index("WIND_HOLD") < phases.index("SWEEP")
    s = json.loads((out / "summary.json").read_text())
    assert s["flights"] == 2 and set(s["full_minus_upwind"]) == {"0.5", "1", "2"}
    assert set(s["full_minus_upwind_sitl"]) == {"0.5", "1", "2"} and s["kinds"]["upwind_sitl"]["flights"] == 2
    assert "straight upwind (SITL)" in (out / "summary.md").read_text()
    assert [g["value"] for g in s["by"]["cast"]] == ["paper", "centred"]
