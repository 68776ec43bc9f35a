"""The navigator against scripted detection sequences, and its properties."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plume_pilot.navigation import Navigator, NavigatorParams, Phase, Strategy, flier_seeds

DT = 0.05
WIND = np.array([[1.0, 0.0]])


def fly(detections, params=None, wind=WIND, seed=1, dt=DT):
    """Run one flier through a detection sequence; returns per-step (t, vel, phase)."""
    nav = Navigator(params or NavigatorParams(), np.array([seed], dtype=np.uint64))
    out = []
    for k, d in enumerate(detections):
        o = nav.step(k * dt, np.array([bool(d)]), wind)
        out.append((k * dt, o.velocity_m_s[0].copy(), int(o.phase[0])))
    return nav, out


def angle_to_upwind(v, wind=(1.0, 0.0)):
    up = -np.asarray(wind) / np.hypot(*wind)
    return math.degrees(math.atan2(up[0] * v[1] - up[1] * v[0], up @ v))


def test_waits_at_rest_until_first_detection():
    nav, out = fly([0] * 40 + [1])
    for _t, v, ph in out[:40]:
        assert ph == Phase.WAIT and np.all(v == 0)
    assert out[40][2] == Phase.IN_PUFF
    np.testing.assert_allclose(out[40][1], [-0.3, 0.0])


def test_surge_lasts_measured_crossing_time():
    on = 12  # 12 detecting steps -> t_c = 12 * DT
    seq = [0] * 5 + [1] * on + [0] * 200
    nav, out = fly(seq)
    t_c = on * DT
    assert nav.state.t_c_s[0] == pytest.approx(t_c)
    t_leave = (5 + on) * DT
    for t, v, ph in out:
        if t_leave - 1e-9 <= t < t_leave + t_c - 1e-9:
            assert ph == Phase.SURGE
            np.testing.assert_allclose(v, [-0.3, 0.0])
    first_cast = next(t for t, _v, ph in out if ph == Phase.CAST)
    assert first_cast == pytest.approx(t_leave + t_c)


def test_cast_legs_duration_angle_bounds_and_alternation():
    on = 10
    seq = [1] * on + [0] * 400
    nav, out = fly(seq, seed=42)
    cast = [(t, v) for t, v, ph in out if ph == Phase.CAST]
    angles = np.array([angle_to_upwind(v) for _t, v in cast])
    # One alpha for the whole cycle, within [30, 120] degrees of upwind.
    mags = np.abs(angles)
    assert np.ptp(mags) < 1e-9
    assert 30 <= mags[0] <= 120
    # Sides alternate, each leg lasting t_c (= 10 steps).
    signs = np.sign(angles)
    runs = np.diff(np.flatnonzero(np.diff(signs) != 0))
    assert np.all(runs == on)
    n_legs = len(np.flatnonzero(np.diff(signs) != 0)) + 1
    assert nav.state.counter_turns[0] == n_legs
    assert nav.state.search_cycles[0] == 1
    # Speed constant throughout.
    for _t, v in cast:
        assert np.hypot(*v) == pytest.approx(0.3)


def test_search_time_is_time_spent_casting():
    seq = [1] * 10 + [0] * 100
    nav, out = fly(seq)
    n_cast_steps = sum(1 for _t, _v, ph in out if ph == Phase.CAST)
    # Search time accrues over intervals that began in CAST; the last one is still open.
    assert nav.state.search_time_s[0] == pytest.approx((n_cast_steps - 1) * DT)


def test_new_detection_resets_cycle_and_new_crossing_time():
    seq = [1] * 10 + [0] * 60 + [1] * 4 + [0] * 100
    nav, out = fly(seq, seed=3)
    assert nav.state.t_c_s[0] == pytest.approx(4 * DT)
    assert nav.state.search_cycles[0] == 2
    i_on = 70
    assert out[i_on][2] == Phase.IN_PUFF
    np.testing.assert_allclose(out[i_on][1], [-0.3, 0])
    # After the second crossing: surge of 4 steps then legs of 4 steps.
    phases = [ph for _t, _v, ph in out[i_on + 4:]]
    assert phases[:4] == [Phase.SURGE] * 4
    assert phases[4] == Phase.CAST
    legs = [np.sign(angle_to_upwind(v)) for _t, v, ph in out[i_on + 8:] if ph == Phase.CAST]
    changes = np.flatnonzero(np.diff(legs) != 0)
    assert np.all(np.diff(changes) == 4)


def test_detection_during_surge_keeps_upwind_and_restarts():
    seq = [1] * 10 + [0] * 3 + [1] * 2 + [0] * 40
    nav, out = fly(seq)
    assert all(ph != Phase.CAST for _t, _v, ph in out[:15 + 2])
    assert nav.state.t_c_s[0] == pytest.approx(2 * DT)
    assert nav.state.search_cycles[0] == 1


def test_angles_redrawn_per_cycle():
    seq = []
    for _ in range(20):
        seq += [1] * 6 + [0] * 30
    nav, out = fly(seq, seed=7)
    alphas = set()
    for _t, v, ph in out:
        if ph == Phase.CAST:
            alphas.add(round(abs(angle_to_upwind(v)), 9))
    assert len(alphas) == nav.state.search_cycles[0] == 20
    assert all(30 <= a <= 120 for a in alphas)


def test_internal_counter_uses_fixed_leg_duration():
    p = NavigatorParams(strategy=Strategy.INTERNAL_COUNTER, counter_s=0.5)
    seq = [1] * 4 + [0] * 200
    nav, out = fly(seq, params=p)
    # Surge still lasts t_c = 4 steps ...
    phases = [ph for _t, _v, ph in out[4:]]
    assert phases[:4] == [Phase.SURGE] * 4 and phases[4] == Phase.CAST
    # ... but legs last the counter (10 steps), not t_c.
    legs = [np.sign(angle_to_upwind(v)) for _t, v, ph in out if ph == Phase.CAST]
    changes = np.flatnonzero(np.diff(legs) != 0)
    assert np.all(np.diff(changes) == 10)


def test_upwind_follows_instantaneous_local_wind():
    nav = Navigator(NavigatorParams(), np.array([1], dtype=np.uint64))
    w = np.array([[0.6, 0.8]])
    o = nav.step(0.0, np.array([True]), w)
    np.testing.assert_allclose(o.velocity_m_s[0], -0.3 * w[0])


def test_calm_wind_holds():
    nav = Navigator(NavigatorParams(), np.array([1], dtype=np.uint64))
    o = nav.step(0.0, np.array([True]), np.array([[0.0, 0.0]]))
    np.testing.assert_array_equal(o.velocity_m_s, [[0.0, 0.0]])


def test_n1_and_n1000_identical_per_flier():
    rng = np.random.default_rng(0)
    n, steps = 1000, 300
    seeds = flier_seeds(rng, n)
    det = rng.random((steps, n)) < 0.08
    wind = rng.normal([1.0, 0.0], 0.2, (steps, n, 2))
    big = Navigator(NavigatorParams(), seeds)
    vb = np.array([big.step(k * DT, det[k], wind[k]).velocity_m_s for k in range(steps)])
    for i in (0, 17, 999):
        one = Navigator(NavigatorParams(), seeds[i:i + 1])
        v1 = np.array([one.step(k * DT, det[k, i:i + 1], wind[k, i:i + 1]).velocity_m_s[0]
                       for k in range(steps)])
        np.testing.assert_array_equal(v1, vb[:, i])
        for k, v in one.counters().items():
            np.testing.assert_array_equal(v, big.counters()[k][i:i + 1])


def test_same_seed_same_numbers():
    rng = np.random.default_rng(1)
    det = rng.random((200, 50)) < 0.1
    outs = []
    for _ in range(2):
        nav = Navigator(NavigatorParams(), flier_seeds(np.random.default_rng(99), 50))
        outs.append(np.array([nav.step(k * DT, det[k], np.tile(WIND, (50, 1))).velocity_m_s
                              for k in range(200)]))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_time_must_not_go_backwards():
    nav = Navigator(NavigatorParams(), np.array([1], dtype=np.uint64))
    nav.step(1.0, np.array([False]), WIND)
    with pytest.raises(ValueError, match="backwards"):
        nav.step(0.5, np.array([False]), WIND)


@pytest.mark.parametrize(
    "kw, name",
    [({"ground_speed_m_s": 0}, "ground_speed_m_s"), ({"alpha_min_deg": 130}, "alpha_min_deg"),
     ({"counter_s": -1}, "counter_s"), ({"strategy": "spiral"}, "strategy")],
)
def test_bad_navigator_params_named(kw, name):
    with pytest.raises(ValueError, match=name):
        NavigatorParams(**kw)


@settings(max_examples=60, deadline=None)
@given(
    det=st.lists(st.booleans(), min_size=1, max_size=120),
    wind=st.tuples(st.floats(-5, 5), st.floats(-5, 5)).filter(lambda w: math.hypot(*w) > 1e-3),
    speed=st.floats(0.05, 3.0),
    seed=st.integers(0, 2**63 - 1),
)
def test_property_speed_and_upwind(det, wind, speed, seed):
    p = NavigatorParams(ground_speed_m_s=speed)
    nav = Navigator(p, np.array([seed], dtype=np.uint64))
    w = np.array([wind])
    started = False
    for k, d in enumerate(det):
        o = nav.step(k * DT, np.array([d]), w)
        v, ph = o.velocity_m_s[0], o.phase[0]
        started |= d
        if not started:
            assert ph == Phase.WAIT and np.all(v == 0)
            continue
        assert math.hypot(*v) == pytest.approx(speed, rel=1e-9)
        if ph in (Phase.IN_PUFF, Phase.SURGE):
            assert abs(angle_to_upwind(v, wind)) < 1e-6
        else:
            assert ph == Phase.CAST
            assert 30 - 1e-6 <= abs(angle_to_upwind(v, wind)) <= 120 + 1e-6
