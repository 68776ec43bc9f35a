"""Arrival and the source estimate (plume_pilot.mission.source) flown on the in-process fake
vehicle with scripted odour: upwind of a point source there is no odour, so leaving the
plume upwind means the source was passed. Lockstep vehicle time, no wall clock."""

from __future__ import annotations

import functools
import math

import pytest
from toy_plume import ConePlume

from plume_pilot.mission import (
    Arrival,
    ArrivalPhase,
    ArrivalRule,
    MissionRunner,
    WindFrame,
    leash_velocity,
    mission_from_dict,
)
from plume_pilot.vehicle.fake import FakeVehicle

SRC = (20.0, 0.0)  # (north, east); the wind blows south, so the plume trails south of it
WIND = (-1.0, 0.0)
LEASH_M = 2.0


def wind_const(t, ned):
    return WIND


def plume_xy(ned):
    """(x downwind of the source, y crosswind) for the constant wind."""
    return SRC[0] - ned[0], ned[1] - SRC[1]


# Odour only downwind of ``x_start_m`` (x = 0 is the source; 0 by default), narrower than
# the other tests' cone.
Plume = functools.partial(ConePlume, SRC, WIND, p_on=0.7, x_start_m=0.0, sigma0_m=0.3, sigma_per_m=0.1)


class Lagged:
    """A first-order sensor (time constant ``tau_s``) in front of ``fn``: it reports y with
    tau dy/dt = c - y, integrated exactly between the vehicle's calls."""

    def __init__(self, fn, tau_s):
        self.fn, self.tau_s = fn, tau_s
        self.y, self.t = 0.0, None

    def __call__(self, t, ned):
        c = self.fn(t, ned)
        if self.t is not None:
            a = math.exp(-(t - self.t) / self.tau_s)
            self.y = c + (self.y - c) * a
        self.t = t
        return self.y


def mission(**arrival):
    return mission_from_dict(
        {
            "sensor": {"threshold": 0.1, **arrival.pop("sensor", {})},
            "strategy": {"navigator": {"ground_speed_m_s": 1.0}},
            "arrival": {
                "odour_level": 3.0,
                "max_upwind_of_last_detection_m": LEASH_M,
                "return_m": 2.0,
                "return_speed_m_s": 0.8,
                "lost_s": 6.0,
                "seek_s": 10.0,
                "goto_speed_m_s": 0.8,
                **arrival,
            },
            "plume_lost": {"after_s": 40.0, "action": "land"},
            "max_mission_time_s": 300,
        },
        "test",
    )


def fly(m, odour, start=(0.0, 0.3, 0.0)):
    events, samples = [], []
    v = FakeVehicle(odour, wind_const, start_ned_m=start)
    r = MissionRunner(m, v, on_sample=samples.append, on_event=lambda t, s: events.append((t, s)))
    out = r.run()
    return out, v, r, events, samples


def max_upwind_of_newest_detection(samples):
    """Over the search: the furthest the vehicle was upwind of the newest detection, and the
    largest upwind command given while beyond the leash."""
    worst, worst_cmd, last_x = -math.inf, -math.inf, None
    for s in samples:
        if s.phase not in ("SEARCH", "WIDE_CAST"):
            continue
        x, _ = plume_xy((s.north_m, s.east_m))
        if s.detected:
            last_x = x if last_x is None else x  # the newest detection's position
        if last_x is None:
            continue
        upwind = last_x - x
        worst = max(worst, upwind)
        if upwind > LEASH_M + 1e-6:
            worst_cmd = max(worst_cmd, s.cmd_n_m_s)  # upwind is north here
    return worst, worst_cmd


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_passes_the_source_declares_estimates_and_stops_there(seed):
    out, v, r, events, samples = fly(mission(), Plume(seed=seed))
    assert out.outcome == "arrived", events[-6:]
    est = r.source_estimate
    assert est is not None and est.n_reentries >= 2
    err = math.hypot(est.north_m - SRC[0], est.east_m - SRC[1])
    assert err <= 1.0, est
    assert est.uncertainty_m > 0
    # The vehicle stopped (landed) at the estimate, not somewhere upwind of the source.
    assert math.hypot(v.pos[0] - est.north_m, v.pos[1] - est.east_m) <= 0.5
    assert out.action == "land" and not v.armed
    # Leash: never more than the leash (plus the vehicle's braking) upwind of the newest
    # detection, and no upwind command once beyond it.
    worst, worst_cmd = max_upwind_of_newest_detection(samples)
    assert worst <= LEASH_M + 0.5
    assert worst_cmd <= 1e-9
    assert any("left the plume upwind" in e for _, e in events)
    assert any("re-entered the plume" in e for _, e in events)


def test_summary_reports_the_estimate(tmp_path):
    from plume_pilot.flight import fly_mission

    v = FakeVehicle(Plume(seed=0), wind_const, start_ned_m=(0.0, 0.3, 0.0))
    res = fly_mission(mission(), v, tmp_path, quiet=True)
    se = res.summary["source_estimate"]
    assert res.summary["outcome"] == "arrived"
    assert math.hypot(se["north_m"] - SRC[0], se["east_m"] - SRC[1]) <= 1.0
    assert se["uncertainty_m"] > 0 and se["n_reentries"] >= 2
    assert se["ned_m"][:2] == [se["north_m"], se["east_m"]]


def test_plume_that_ends_short_is_never_arrival():
    # The odour stops 8 m downwind of the source and is weak there (no young puffs): the
    # vehicle finds the plume's upwind edge but never declares it the source.
    out, v, r, events, samples = fly(mission(), Plume(x_start_m=8.0, amp=10.0))
    assert out.outcome != "arrived", events[-6:]
    assert r.plume.peak_odour < 3.0
    worst, worst_cmd = max_upwind_of_newest_detection(samples)
    assert worst <= LEASH_M + 0.5 and worst_cmd <= 1e-9
    # It stayed near the edge, never flew on into the clean air upwind of it.
    xs = [plume_xy((s.north_m, s.east_m))[0] for s in samples if s.phase == "SEARCH"]
    assert min(xs) >= 8.0 - LEASH_M - 0.5


def test_plume_lost_early_is_no_false_arrival():
    # Strong odour at first, then the source stops: no re-entry, so no arrival.
    out, v, r, events, samples = fly(mission(), Plume(off_after_s=20.0, amp=200.0))
    assert r.plume.peak_odour >= 3.0  # the young-puff level was met before the plume went
    assert out.outcome == "plume_lost" and out.action == "land", events[-6:]
    assert r.arrival.confirmations == 0 and r.arrival.declared is None


def test_lagged_sensor_compensated_still_finds_the_source():
    tau = 0.5
    out, v, r, events, samples = fly(mission(sensor={"lag_s": tau}), Lagged(Plume(seed=1), tau))
    assert out.outcome == "arrived", events[-6:]
    est = r.source_estimate
    assert math.hypot(est.north_m - SRC[0], est.east_m - SRC[1]) <= 1.0, est


def test_leash_cuts_only_the_upwind_component():
    down = (-1.0, 0.0)  # downwind is south
    # 1 m upwind of the newest detection: untouched.
    assert leash_velocity((21.0, 0.0), (1.0, 0.5), (20.0, 0.0), down, 2.0) == ((1.0, 0.5), False)
    # 2.5 m upwind: the upwind (north) part is removed, crosswind kept; downwind passes.
    (vn, ve), cut = leash_velocity((22.5, 0.0), (1.0, 0.5), (20.0, 0.0), down, 2.0)
    assert cut and vn == pytest.approx(0.0) and ve == pytest.approx(0.5)
    assert leash_velocity((22.5, 0.0), (-1.0, 0.5), (20.0, 0.0), down, 2.0) == ((-1.0, 0.5), True)


def test_wind_frame_averages_the_direction():
    f = WindFrame(tau_s=10.0)
    assert f.downwind is None
    f.update(0.0, (0.0, 2.0))
    assert f.downwind == pytest.approx((0.0, 1.0))
    f.update(1.0, None)  # no estimate: kept
    f.update(1.0, (0.0, 0.0))  # calm: no direction, kept
    for k in range(1, 11):
        f.update(k * 1.0, (2.0, 0.0))  # turned to north over 10 s of a 10 s average
    n, e = f.downwind
    assert 0.6 < n < 1.0 and 0.0 < e < 0.6


def _scripted_pass(rule, t, w, x_edge_m=10.0, step_m=0.5, speed_m_s=1.0, stop_m=math.inf):
    """One scripted pass (wind to the south: upwind is north): detections 1 s apart from
    5 m downwind of ``x_edge_m`` up to it, then upwind into clean air, ``step_m`` (up to
    ``stop_m``) every 0.1 s at ``speed_m_s``, until the rule leaves TRACK. Returns the time
    and the north position after it."""
    for k in range(6):
        rule.step(t, (x_edge_m - 5 + k, 0.0), (1.0, 0.0), w)
        rule.on_detection(t, (x_edge_m - 5 + k, 0.0), 5.0)
        t += 1.0
    n = x_edge_m
    while rule.phase is ArrivalPhase.TRACK:
        n = min(n + step_m, stop_m)
        rule.step(t, (n, 0.0), (speed_m_s, 0.0), w)
        t += 0.1
        assert n < x_edge_m + 10.0  # it left TRACK long before
    return t, n


def test_rule_moves_the_edge_when_a_reentry_reaches_further_upwind():
    # Wind to the south: "upwind" is north. Scripted, no vehicle.
    rule = ArrivalRule(Arrival(odour_level=1.0, max_upwind_of_last_detection_m=2.0, min_reentries=2))
    w = (-1.0, 0.0)

    def pass_through(t, x_edge):
        t, n = _scripted_pass(rule, t, w, x_edge)
        assert n <= x_edge + 2.5
        return t

    t = pass_through(0.0, 10.0)  # first pass: the edge at 10 m north
    assert rule.phase is ArrivalPhase.RETURN and rule.confirmations == 0
    t = pass_through(t, 14.0)  # re-entry reaches 4 m further: the edge moves, no confirmation
    assert rule.n_reentries == 1 and rule.confirmations == 0
    t = pass_through(t, 14.3)  # within confirm_m: confirms
    assert rule.confirmations == 1 and rule.phase is ArrivalPhase.RETURN
    t = pass_through(t, 13.8)
    assert rule.phase is ArrivalPhase.GOTO and rule.declared is not None
    assert rule.declared.north_m == pytest.approx(14.3) and rule.declared.n_reentries == 3
    assert "re-entered the plume 3x" in rule.reason()


def test_line_hold_flies_back_onto_the_line_through_the_detection():
    from plume_pilot.mission import line_hold_velocity

    # Surging north (upwind) at 0.5 m/s, 0.2 m east of the line through the detection at
    # (10, 0): the correction points west, gain x offset, and leaves the along-line speed.
    vn, ve = line_hold_velocity((12.0, 0.2), (0.5, 0.0), (10.0, 0.0), 1.5, 0.5)
    assert vn == pytest.approx(0.5) and ve == pytest.approx(-0.3)
    # Capped, and nothing to hold on the line itself or at rest.
    assert line_hold_velocity((12.0, 2.0), (0.5, 0.0), (10.0, 0.0), 1.5, 0.5)[1] == pytest.approx(-0.5)
    assert line_hold_velocity((12.0, 0.0), (0.5, 0.0), (10.0, 0.0), 1.5, 0.5) == pytest.approx((0.5, 0.0))
    assert line_hold_velocity((12.0, 0.3), (0.0, 0.0), (10.0, 0.0), 1.5, 0.5) == (0.0, 0.0)


def test_a_lost_exit_far_enough_upwind_counts_as_upwind():
    # Wind to the south: "upwind" is north. Detections up to 10 m north, then the vehicle
    # drifts 2.2 m further north (short of the 3.5 m leash) and no odour for lost_s.
    def run(upwind_exit_m):
        rule = ArrivalRule(
            Arrival(
                odour_level=1.0, max_upwind_of_last_detection_m=3.5, lost_s=5.0, upwind_exit_m=upwind_exit_m
            )
        )
        _scripted_pass(rule, 0.0, (-1.0, 0.0), step_m=0.05, speed_m_s=0.5, stop_m=12.2)
        return rule

    assert run(2.0).last_exit_upwind and run(2.0).exits == 1
    assert not run(None).last_exit_upwind and run(None).exits == 0
    assert not run(2.5).last_exit_upwind  # it was only 2.2 m upwind of the newest detection


def _declare(rule, w=(-1.0, 0.0)):
    """Scripted passes (wind to the south: upwind is north), each with detections up to 10 m
    north and then upwind into clean air, until arrival is declared; the time after it."""
    t = 0.0
    for _ in range(rule.cfg.min_reentries + 1):
        t, _n = _scripted_pass(rule, t, w)
    return t


def test_confirming_pass_goes_through_the_estimate_and_upwind_of_it_then_back():
    # Declared with the vehicle 3.5 m upwind of the edge: the pass flies back to the
    # estimate, then confirm_pass_m upwind of it, then to the estimate to end there.
    cfg = Arrival(odour_level=1.0, max_upwind_of_last_detection_m=3.5, edge_offset_m=0.5, confirm_pass_m=2.0)
    rule = ArrivalRule(cfg)
    t = _declare(rule)
    assert rule.phase is ArrivalPhase.PASS and rule.declared.north_m == pytest.approx(10.5)
    w, pos, path = (-1.0, 0.0), [13.5, 0.0], []
    while not rule.arrived:
        vn, ve = rule.step(t, tuple(pos), (0.0, 0.0), w)
        pos[0] += vn * 0.1
        pos[1] += ve * 0.1
        path.append((rule.phase, pos[0]))
        t += 0.1
        assert t < 500
    # Down to the estimate, up to 2 m beyond it, back: never beyond the leash from the edge.
    pass_north = [n for ph, n in path if ph is ArrivalPhase.PASS]
    assert min(pass_north) <= 10.5 + cfg.goto_tolerance_m
    assert max(n for ph, n in path if ph is ArrivalPhase.PASS and path.index((ph, n)) > 0) >= 12.5 - 0.35
    assert max(n for _, n in path) <= 10.0 + 3.5 + 1e-9
    assert abs(pos[0] - 10.5) <= cfg.goto_tolerance_m + 0.05
    assert rule.declared.north_m == pytest.approx(10.5)  # nothing on the pass: unchanged


def test_odour_on_the_pass_moves_the_estimate_and_the_pass_on_upwind():
    cfg = Arrival(odour_level=1.0, max_upwind_of_last_detection_m=3.5, edge_offset_m=0.5, confirm_pass_m=2.0)
    rule = ArrivalRule(cfg)
    t = _declare(rule)
    w = (-1.0, 0.0)
    rule.step(t, (10.5, 0.0), (0.0, 0.0), w)  # at the estimate: on to the pass's end
    rule.on_detection(t, (9.6, 0.0), 5.0)  # downwind of the edge: nothing moves
    assert rule.declared.north_m == pytest.approx(10.5)
    rule.on_detection(t, (11.6, 0.1), 5.0)  # 1.6 m upwind of the edge
    assert rule.phase is ArrivalPhase.PASS
    assert rule.declared.north_m == pytest.approx(12.1) and rule.declared.east_m == pytest.approx(0.1)
    # The pass now ends 2 m upwind of the new estimate, on its crosswind line.
    (vn, ve) = rule.step(t + 0.1, (12.0, 0.1), (0.0, 0.0), w)
    assert vn > 0 and abs(ve) < 1e-9
    assert rule._target == pytest.approx((14.1, 0.1))


def test_confirming_pass_never_goes_beyond_the_leash():
    cfg = Arrival(odour_level=1.0, max_upwind_of_last_detection_m=3.5, edge_offset_m=0.5, confirm_pass_m=10.0)
    rule = ArrivalRule(cfg)
    t = _declare(rule)
    rule.step(t, (10.5, 0.0), (0.0, 0.0), (-1.0, 0.0))  # at the estimate: the pass's end next
    assert rule._target == pytest.approx((13.5, 0.0))  # edge 10 + leash 3.5


def test_confirming_pass_flown_crosses_the_source_line_and_lands_at_the_estimate():
    # The lagged fake vehicle (0.3 s) in the scripted plume: declared, then a pass upwind of
    # the estimate before landing at it.
    out, v, r, events, samples = fly(mission(confirm_pass_m=1.5, edge_offset_m=0.3), Plume(seed=0))
    assert out.outcome == "arrived", events[-6:]
    assert any("confirming pass" in e for _, e in events)
    est = r.source_estimate
    t_pass = next(t for t, e in events if "confirming pass" in e)
    after = [s for s in samples if s.t_s >= t_pass and s.phase == "SEARCH"]
    # It flew upwind (north) of the estimate by the pass (within the goto tolerance), so
    # across the source line, and ended (landed) at the estimate.
    tol = r.mission.arrival.goto_tolerance_m
    assert max(s.north_m for s in after) >= est.north_m + 1.5 - tol - 0.05
    assert max(s.north_m for s in after) > SRC[0]
    assert math.hypot(v.pos[0] - est.north_m, v.pos[1] - est.east_m) <= 0.5 and not v.armed
    worst, worst_cmd = max_upwind_of_newest_detection(samples)
    assert worst <= LEASH_M + 0.5


def test_confirming_pass_gives_way_to_the_mission_time_limit():
    cfg = Arrival(odour_level=1.0, max_upwind_of_last_detection_m=3.5, edge_offset_m=0.5, confirm_pass_m=2.0)
    w = (-1.0, 0.0)
    # Time enough: the pass is flown.
    rule = ArrivalRule(cfg)
    rule.deadline_s = 1000.0
    t = _declare(rule)
    rule.step(t, (13.5, 0.0), (0.0, 0.0), w)
    assert rule.phase is ArrivalPhase.PASS
    # Declared with 7 s left, 3 m from the estimate at 0.5 m/s (6 s + the 5 s margin):
    # straight to the estimate.
    rule = ArrivalRule(cfg)
    t = _declare(rule)
    rule.deadline_s = t + 7.0
    rule.step(t, (13.5, 0.0), (0.0, 0.0), w)
    assert rule.phase is ArrivalPhase.GOTO and rule._target == pytest.approx((10.5, 0.0))
