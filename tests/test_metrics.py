"""Flight metrics from trajectories."""

import numpy as np
import pytest

from plume_pilot.metrics import crossing, flight_metrics, judge, lateral_deviation, success_rates


def test_straight_upwind_flight():
    t = np.arange(0, 31, 0.5)
    xy = np.stack([9.0 - 0.3 * t, np.full_like(t, 0.1)], axis=1)
    m = flight_metrics(t, xy, t_start_s=0.0)
    assert m.crossed and m.crossing_y_m == pytest.approx(0.1)
    assert m.flight_time_s == pytest.approx(30.0)
    assert m.trajectory_length_m == pytest.approx(9.0)
    assert m.lateral_deviation == pytest.approx(0.0, abs=1e-12)
    assert m.success(0.15) and not m.success(0.05)


def test_flight_time_counts_from_take_off_and_stops_at_source_line():
    t = np.arange(0, 60, 1.0)
    x = np.where(t < 10, 5.0, 5.0 - 0.5 * (t - 10))
    xy = np.stack([x, np.zeros_like(t)], axis=1)
    m = flight_metrics(t, xy, t_start_s=10.0)
    assert m.flight_time_s == pytest.approx(10.0)
    assert m.trajectory_length_m == pytest.approx(5.0)


def test_never_crossed():
    t = np.arange(0, 10, 1.0)
    xy = np.stack([5 - 0.1 * t, np.zeros_like(t)], axis=1)
    m = flight_metrics(t, xy, t_start_s=0.0)
    assert not m.crossed and not m.success(10.0)
    assert m.flight_time_s == pytest.approx(9.0)


def test_not_started():
    m = flight_metrics(np.arange(3.0), np.zeros((3, 2)), t_start_s=None)
    assert not m.started and not m.success(1.0)


def test_lateral_deviation_of_a_triangle():
    # Out 1 m sideways and back over a 4 m chord, sampled every second.
    t = np.arange(0, 5.0)
    xy = np.array([[4, 0], [3, 0.5], [2, 1.0], [1, 0.5], [0, 0.0]])
    assert lateral_deviation(t, xy, 1.0) == pytest.approx((0.5 + 1.0 + 0.5) / 4)
    # Resampling makes it independent of the recording rate.
    tf = np.linspace(0, 4, 401)
    xyf = np.stack([np.interp(tf, t, xy[:, 0]), np.interp(tf, t, xy[:, 1])], axis=1)
    assert lateral_deviation(tf, xyf, 1.0) == pytest.approx(0.5)


def test_crossing_interpolates():
    i, t, y = crossing(np.array([0.0, 1.0]), np.array([[0.5, 0.0], [-0.5, 1.0]]))
    assert i == 1 and t == pytest.approx(0.5) and y == pytest.approx(0.5)


def test_success_rates_exclude_not_started():
    y = np.array([0.1, 0.3, np.nan, np.nan])
    crossed = np.array([True, True, False, False])
    started = np.array([True, True, True, False])
    r = success_rates(y, crossed, started, [0.15, 0.5])
    assert r == {0.15: pytest.approx(1 / 3), 0.5: pytest.approx(2 / 3)}


def test_judge_counts_only_the_search():
    summary = {"outcome": "arrived", "times_s": {"end": 10.0}}
    states = [{"t_s": t, "plume_xy_m": [10.0 - t * 0.5, 0.0]} for t in range(0, 21)]
    final = {
        "success": {"0.5": True, "2": True},
        "crossing_t_s": 20.0,
        "crossing_plume_y_m": 0.0,
        "failsafes": [],
    }
    v = judge(summary, states, final)
    # At t = 10 s the vehicle was 5 m from the source; what happened after (e.g. an RTL
    # through the source) does not count.
    assert v["closest_approach_m"] == 5.0 and not v["success"] and not v["crossed_source_line"]
    v = judge({"outcome": "arrived", "times_s": {"end": 20.0}}, states, final)
    assert v["success"] and v["crossed_source_line"] and v["crossing_success"]["0.5"]
    assert v["pilot_claim_correct"]
    # Reached but not recognised: the truth says success, the pilot's claim is wrong.
    v = judge({"outcome": "plume_lost", "times_s": {"end": 20.0}}, states, final)
    assert v["success"] and not v["arrival_declared"] and not v["pilot_claim_correct"]
    # A false arrival claim 5 m from the source.
    v = judge({"outcome": "arrived", "times_s": {"end": 10.0}}, states, final)
    assert not v["success"] and not v["pilot_claim_correct"]
    v = judge({"outcome": "max_time", "times_s": {"end": 10.0}}, states, final)
    assert not v["success"] and v["pilot_claim_correct"]
