"""The confirming pass's zigzag (plume_pilot.mission.confirm_pass) and the withdrawal of a
declaration on odour met well upwind of the edge it rested on (ArrivalRule, withdraw_m).
Scripted detections, no vehicle, vehicle time only."""

from __future__ import annotations

import math

import pytest
from test_arrival import _declare

from plume_pilot.mission import Arrival, ArrivalPhase, ArrivalRule, mission_from_dict
from plume_pilot.mission.confirm_pass import pass_waypoints

W = (-1.0, 0.0)  # wind to the south: upwind is north, crosswind is east


def test_straight_pass_is_just_its_end():
    assert pass_waypoints((0.0, 0.0), (3.0, 0.0), (-1.0, 0.0), None) == [(3.0, 0.0)]


def test_zigzag_alternates_sides_advances_upwind_and_ends_on_the_line():
    pts = pass_waypoints((10.0, 0.0), (12.7, 0.0), (-1.0, 0.0), 1.0)
    assert len(pts) == 4  # ceil(2.7 / 1.0) = 3 legs, then the end
    easts = [e for _, e in pts[:-1]]
    assert all(abs(abs(e) - 1.0) < 1e-12 for e in easts)
    assert all(a * b < 0 for a, b in zip(easts, easts[1:], strict=False))  # alternating
    norths = [n for n, _ in pts]
    assert norths == sorted(norths) and norths[-1] == pytest.approx(12.7)
    # No leg advances more than the width upwind (it crosses the line at 45 deg or steeper).
    prev = 10.0
    for n, _ in pts[:-1]:
        assert n - prev <= 1.0 + 1e-12
        prev = n
    assert pts[-1] == (12.7, 0.0)


def test_zigzag_has_two_legs_at_least():
    pts = pass_waypoints((0.0, 0.0), (0.5, 0.0), (-1.0, 0.0), 2.0)
    assert len(pts) == 3 and {math.copysign(1, e) for _, e in pts[:2]} == {1.0, -1.0}


def _cfg(**kw):
    return Arrival(
        odour_level=1.0, max_upwind_of_last_detection_m=3.5, edge_offset_m=0.5, confirm_pass_m=2.0, **kw
    )


def test_declared_pass_flies_the_zigzag():
    rule = ArrivalRule(_cfg(confirm_pass_width_m=1.5))
    t = _declare(rule)
    assert rule.phase is ArrivalPhase.PASS
    legs = rule._pass_legs
    assert len(legs) == 3 and abs(legs[0][1]) == pytest.approx(1.5)
    assert legs[1][1] == pytest.approx(-legs[0][1])
    # Flown: it visits both sides before the end, then lands at the estimate.
    pos, easts = [13.5, 0.0], []
    while not rule.arrived:
        vn, ve = rule.step(t, tuple(pos), (0.0, 0.0), W)
        pos[0] += vn * 0.1
        pos[1] += ve * 0.1
        easts.append(pos[1])
        t += 0.1
        assert t < 500
    assert max(easts) > 1.2 and min(easts) < -1.2
    assert math.hypot(pos[0] - 10.5, pos[1]) <= rule.cfg.goto_tolerance_m + 0.05


def test_odour_well_upwind_of_the_edge_withdraws_the_declaration():
    rule = ArrivalRule(_cfg(withdraw_m=1.8))
    t = _declare(rule)  # declared on the edge at 10 m north
    assert rule.phase is ArrivalPhase.PASS and rule.declared is not None
    rule.on_detection(t, (11.5, 0.0), 5.0)  # 1.5 m upwind: within withdraw_m, the pass goes on
    assert rule.phase is ArrivalPhase.PASS and rule.declared.north_m == pytest.approx(12.0)
    rule.on_detection(t + 1, (12.0, 0.3), 5.0)  # 2.0 m upwind of the declared edge: withdrawn
    assert rule.phase is ArrivalPhase.TRACK and rule.declared is None and rule.confirmations == 0
    assert not rule.declared_phase and rule.estimate() is not None
    # Tracking on: the edge is the new detection, and the leash now counts from it.
    assert rule.edge.edge()[:2] == pytest.approx((12.0, 0.3))
    assert rule.edge.last_ne_m == pytest.approx((12.0, 0.3))


def test_without_withdraw_m_odour_on_the_pass_only_moves_the_estimate():
    rule = ArrivalRule(_cfg())
    t = _declare(rule)
    rule.on_detection(t, (14.0, 0.0), 5.0)
    assert rule.phase is ArrivalPhase.PASS and rule.declared.north_m == pytest.approx(14.5)


def test_withdrawn_rule_can_declare_again():
    rule = ArrivalRule(_cfg(withdraw_m=1.8))
    t = _declare(rule)
    rule.on_detection(t, (13.0, 0.0), 5.0)
    assert rule.phase is ArrivalPhase.TRACK
    # New passes with their edge at 13 m confirm it again.
    from test_arrival import _scripted_pass

    for _ in range(rule.cfg.min_reentries + 1):
        t, _n = _scripted_pass(rule, t + 1, W, x_edge_m=13.0)
        if rule.declared_phase:
            break
    assert rule.declared_phase and rule.declared.north_m == pytest.approx(13.5)


@pytest.mark.parametrize(
    "arrival, message",
    [
        ({"confirm_pass_width_m": 1.0}, "need confirm_pass_m"),
        ({"withdraw_m": 1.0}, "need confirm_pass_m"),
        ({"confirm_pass_m": 2.0, "confirm_pass_width_m": -1.0}, "confirm_pass_width_m"),
        ({"confirm_pass_m": 2.0, "withdraw_m": 0.0}, "withdraw_m"),
    ],
)
def test_bad_pass_keys_are_refused_naming_the_key(arrival, message):
    with pytest.raises(ValueError, match=message):
        mission_from_dict({"sensor": {"threshold": 0.1}, "arrival": arrival}, "test")
