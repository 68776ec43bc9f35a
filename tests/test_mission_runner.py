"""The mission runner against the in-process fake vehicle (injected, lockstep clock): the
rules and failsafes at exact vehicle times, in milliseconds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from script_util import load_script
from toy_plume import ConePlume

from plume_pilot.mission import (
    Action,
    Arrival,
    Geofence,
    MissionRunner,
    WideCast,
    WideCastConfig,
    altitude_hold_down_m_s,
    clamp_to_geofence,
    mission_from_dict,
)
from plume_pilot.vehicle.base import Mode
from plume_pilot.vehicle.fake import FakeFaults, FakeVehicle

WIND = (-1.0, 0.0)  # air moving south: the plume trails south of the source


def wind_const(t, ned):
    return WIND


BASE = {
    "sensor": {"threshold": 0.0635},
    "strategy": {"navigator": {"ground_speed_m_s": 1.0}},
    "arrival": {"odour_level": 3.0},
    "max_mission_time_s": 120,
}


def mission(**over):
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k].update(v)
        else:
            d[k] = v
    return mission_from_dict(d, "test")


def fly(m, odour=None, wind=wind_const, **kw):
    events, samples = [], []
    v = FakeVehicle(odour or ConePlume(), wind, start_ned_m=(0.0, 0.5, 0.0), **kw)
    r = MissionRunner(m, v, on_sample=samples.append, on_event=lambda t, s: events.append((t, s)))
    out = r.run()
    return out, v, r, events, samples


def test_reaches_source_and_lands():
    out, v, r, events, samples = fly(mission())
    assert out.outcome == "arrived", events[-5:]
    assert out.exit_code == 0
    end = [s for s in samples if s.phase == "SEARCH"][-1]
    # Arrival was declared within a few metres of the (unknown to the pilot) source.
    assert math.hypot(end.north_m - 20.0, end.east_m) < 3.0
    assert out.action == "land" and not v.armed
    # Setpoints went out at the navigator rate, upwind (north) on average.
    cmds = np.array([s.cmd_n_m_s for s in samples if s.phase == "SEARCH"])
    assert cmds.mean() > 0.2
    # Search samples are at the navigator's vehicle-time step.
    t = np.array([s.t_s for s in samples if s.phase == "SEARCH"])
    assert np.allclose(np.diff(t), 0.1, atol=1e-6)


def test_no_odour_ends_at_max_time_safely():
    out, v, r, events, _ = fly(mission(max_mission_time_s=20), odour=lambda t, p: 0.0)
    assert out.outcome == "max_time" and out.exit_code == 1
    assert abs(out.t_end_s - 20.0) < 0.2
    assert out.action == "land" and not v.armed


def test_odour_silent_is_no_detection_warned_once():
    plume = ConePlume()
    silent = lambda t, p: plume(t, p) if t < 6.0 else None  # noqa: E731
    out, v, r, events, samples = fly(
        mission(max_mission_time_s=30, plume_lost={"after_s": 5, "action": "hold"}), odour=silent
    )
    warns = [e for e in events if "odour readings stale" in e[1]]
    assert len(warns) == 1
    after = [s for s in samples if s.t_s > 7.5 and s.phase == "SEARCH"]
    assert after and not any(s.detected for s in after)
    # With no detections the plume-lost rule ends the flight with its action.
    assert out.outcome == "plume_lost" and out.action == "hold"


def test_wind_missing_holds_position():
    plume = ConePlume()
    wind = lambda t, p: WIND if t < 8.0 else None  # noqa: E731
    out, v, r, events, samples = fly(mission(max_mission_time_s=25), odour=plume, wind=wind)
    hold = [s for s in samples if s.phase == "WIND_HOLD"]
    assert hold, "never entered wind hold"
    assert all(s.cmd_n_m_s == 0 and s.cmd_e_m_s == 0 for s in hold)
    late = [s for s in hold if s.t_s > 15]
    assert max(math.hypot(s.vn_m_s, s.ve_m_s) for s in late) < 0.05
    assert sum("wind estimate missing" in e[1] for e in events) == 1
    assert out.outcome == "max_time"


def test_wind_settle_holds_until_the_estimate_was_valid_that_long():
    # The wind is there from the start; the search waits wind_settle_s of valid wind in it.
    out, v, r, events, samples = fly(mission(failsafes={"wind_settle_s": 6.0}))
    search = [s for s in samples if s.phase in ("WIND_HOLD", "SEARCH", "SWEEP")]
    t0 = search[0].t_s
    hold = [s for s in search if s.phase == "WIND_HOLD"]
    assert hold and all(s.cmd_n_m_s == 0 and s.cmd_e_m_s == 0 for s in hold)
    # Held for 6 s of search (to within one 0.1 s step), then never again.
    assert hold[0].t_s == pytest.approx(t0) and t0 + 5.85 <= hold[-1].t_s <= t0 + 6.05
    assert all(s.phase != "WIND_HOLD" for s in search if s.t_s >= t0 + 6.1)
    assert sum("wind estimate to settle" in e[1] for e in events) == 1
    assert sum("wind estimate settled" in e[1] for e in events) == 1
    assert out.outcome == "arrived"


def test_wind_settle_restarts_after_a_break_and_only_before_settling():
    # Wind missing 2-6 s into the search (stale, so invalid, from 4 s: wind_stale_s 2)
    # restarts the settle clock; once settled it is not waited for again.
    box: dict = {}

    def wind(t, p):
        t0 = box.get("t0")
        if t0 is not None and 2.0 <= t - t0 < 6.0:
            return None
        return WIND

    m = mission(max_mission_time_s=40, failsafes={"wind_settle_s": 5.0})
    events, samples = [], []

    def on_sample(s):
        if s.phase in ("WIND_HOLD", "SEARCH") and "t0" not in box:
            box["t0"] = s.t_s
        samples.append(s)

    v = FakeVehicle(ConePlume(), wind, start_ned_m=(0.0, 0.5, 0.0))
    MissionRunner(m, v, on_sample=on_sample, on_event=lambda t, s: events.append((t, s))).run()
    t0 = box["t0"]
    settled = [t for t, e in events if "wind estimate settled" in e]
    assert len(settled) == 1
    # Valid again from t0 + 6: settled 5 s later, not 5 s after the search began.
    assert t0 + 11.0 - 0.15 <= settled[0] <= t0 + 11.0 + 0.15
    assert any(s.phase == "WIND_HOLD" and t0 + 7.0 < s.t_s < t0 + 10.5 for s in samples)
    flying = [s for s in samples if settled[0] + 0.05 < s.t_s < t0 + 20.0]
    assert flying and all(s.phase != "WIND_HOLD" for s in flying)


def test_arming_denied_exits_3_without_flying():
    out, v, *_ = fly(mission(), faults=FakeFaults(deny_arming=True))
    assert out.outcome == "arming_denied" and out.exit_code == 3
    assert not v.armed and max(-v.pos[2], 0) == 0


def test_arming_waits_for_the_autopilots_pre_arm_verdict():
    # The vehicle reports "not ready to arm" (SYS_STATUS pre-arm check) for 3 s: the runner
    # asks once, when it is ready, instead of being refused and retrying.
    out, v, r, events, _ = fly(mission(), faults=FakeFaults(not_ready_until_s=3.0))
    assert out.outcome == "arrived"
    arms = [c for c in v.commands if c[1] == "arm"]
    assert len(arms) == 1 and arms[0][0] >= 3.0
    assert "arm_retry" not in out.failsafes
    assert any("pre-arm" in text for _t, text in events)


def test_arming_not_ready_past_the_timeout_asks_and_reports_the_refusal():
    m = mission()
    t_out = m.failsafes.arm_timeout_s
    out, v, *_ = fly(m, faults=FakeFaults(not_ready_until_s=t_out + 100.0))
    assert out.outcome == "arming_denied"
    assert [c for c in v.commands if c[1] == "arm"][0][0] > t_out


@pytest.mark.parametrize("result", ["FAILED", "DENIED"])
def test_arming_retried_while_pre_arm_checks_settle(result):
    # ArduPilot answers FAILED while its pre-arm checks fail (e.g. the EKF still aligning
    # after boot), older PX4 DENIED while its land detector has not reported yet: both clear
    # by themselves, so arming is retried (within arm_timeout_s) instead of giving up.
    from plume_pilot.vehicle.base import CommandRejected

    v = FakeVehicle(ConePlume(), wind_const, start_ned_m=(0.0, 0.5, 0.0))
    orig = v.arm

    def arm():
        if v.t_s < 3.0:
            v.commands.append((v.t_s, "arm"))
            raise CommandRejected("arm", result)
        orig()

    v.arm = arm
    events = []
    out = MissionRunner(mission(), v, on_event=lambda t, s: events.append(s)).run()
    assert out.outcome == "arrived", events[-3:]
    assert "arm_retry" in out.failsafes
    # Refused from the pre-arm verdict (1 s) until 3 s, retried every 0.5 s meanwhile.
    assert sum(1 for c in v.commands if c[1] == "arm" and c[0] < 3.0) >= 4


def test_arming_refusal_that_cannot_clear_ends_at_once():
    from plume_pilot.vehicle.base import CommandRejected

    v = FakeVehicle(ConePlume(), wind_const)

    def arm():
        v.commands.append((v.t_s, "arm"))
        raise CommandRejected("arm", "UNSUPPORTED")

    v.arm = arm
    out = MissionRunner(mission(), v, on_event=lambda t, s: None).run()
    assert out.outcome == "arming_denied" and out.exit_code == 3 and "UNSUPPORTED" in out.reason
    assert [c[1] for c in v.commands] == ["arm"] and not v.armed


def test_arming_that_never_clears_ends_at_the_arm_timeout():
    m = mission(failsafes={"arm_timeout_s": 5.0})
    out, v, *_ = fly(m, faults=FakeFaults(deny_arming=True))
    assert out.outcome == "arming_denied" and "for 5.0s" in out.reason
    assert 5.0 < out.t_end_s < 6.0 and not v.armed


def test_offboard_refused_stops_commanding():
    out, v, *_ = fly(mission(), faults=FakeFaults(refuse_offboard=True))
    assert out.outcome == "command_rejected" and out.exit_code == 3
    assert not v.streaming
    # Nothing more was asked of the vehicle after the refusal (it hovers in its own hold).
    assert v.commands[-1][1] == "start_offboard"
    assert v.mode is not Mode.OFFBOARD and v.armed


def test_mode_takeover_stops_commanding():
    out, v, r, events, samples = fly(mission(), faults=FakeFaults(mode_takeover=(8.0, Mode.MANUAL)))
    assert out.outcome == "mode_changed" and out.exit_code == 1
    assert v.mode is Mode.MANUAL, "the pilot fought the takeover"
    assert not v.streaming
    # Nothing at all was commanded after the takeover (re-entering offboard included).
    assert not [c for c in v.commands if c[0] >= 8.0]
    assert not [sp for sp in v.setpoints if sp[0] > 8.0 + 1e-6]


def test_link_drop_stops_then_resumes():
    m = mission(failsafes={"link_timeout_s": 1.0})
    out, v, r, events, samples = fly(m, faults=FakeFaults(link_drop=(8.0, 4.0)))
    assert "link_lost" in out.failsafes
    assert any("LINK LOST" in e[1] for e in events) and any("resumed" in e[1] for e in events)
    # During the drop nothing was streamed; the autopilot's failsafe (hold) took over.
    assert not [sp for sp in v.setpoints if 9.2 < sp[0] < 12.0]
    assert any(e[1] == "offboard_loss_failsafe" for e in v.events)
    assert out.outcome == "arrived"


def test_link_drop_exit_when_configured():
    m = mission(failsafes={"link_timeout_s": 1.0, "on_link_restored": "exit"})
    out, v, *_ = fly(m, faults=FakeFaults(link_drop=(8.0, 4.0)))
    assert out.outcome == "link_lost" and out.exit_code == 3
    assert v.mode is Mode.HOLD  # left to the autopilot


def test_link_never_restored_exit_3():
    m = mission(failsafes={"link_timeout_s": 1.0, "link_restore_wait_s": 5.0})
    out, v, *_ = fly(m, faults=FakeFaults(link_drop=(8.0, 1000.0)))
    assert out.outcome == "link_lost" and out.exit_code == 3


def test_low_battery_returns():
    out, v, *_ = fly(mission(battery={"low_pct": 90.0, "action": "rtl"}), battery_drain_pct_s=1.0)
    assert out.outcome == "low_battery" and out.action == "rtl"
    assert 8.5 < out.t_end_s < 11.5  # 100% -> 90% at 1 %/s of armed time
    assert not v.armed and math.hypot(v.pos[0], v.pos[1] - 0.5) < 0.5


def test_geofence_clamps_and_breach_triggers_action():
    # Fence 8 m around the start: the source (20 m) is outside; the pilot must stop inside.
    out, v, r, events, samples = fly(mission(geofence={"radius_m": 8.0, "margin_m": 1.0}))
    pos = np.array([[s.north_m, s.east_m - 0.5] for s in samples])
    assert np.hypot(pos[:, 0], pos[:, 1]).max() < 8.0
    assert out.outcome == "max_time"
    # A tight clamp and a sluggish vehicle overshoot: that is a breach.
    out, v, r, events, samples = fly(
        mission(geofence={"radius_m": 8.0, "margin_m": 0.0, "brake_time_s": 0.05, "action": "land"}),
        velocity_tau_s=1.5,
    )
    assert out.outcome == "geofence" and out.action == "land", events[-3:]


def test_stop_holds_then_ends():
    m = mission()
    v = FakeVehicle(ConePlume(), wind_const)
    r = MissionRunner(m, v, on_event=lambda t, s: None)
    orig = v.wait_until

    def wait(t, timeout_s):
        tel = orig(t, timeout_s)
        if tel.t_s >= 6.0:
            r.stop()
        return tel

    v.wait_until = wait
    out = r.run()
    assert out.outcome == "interrupted" and out.exit_code == 130
    assert out.action == "hold" and v.mode is Mode.HOLD and not v.streaming and v.armed


def test_transit_waypoint_reached_first():
    m = mission(transit={"north_m": 5.0, "east_m": 3.0, "speed_m_s": 2.0})
    out, v, r, events, samples = fly(m, odour=lambda t, p: 0.0, wind=wind_const)
    tr = [s for s in samples if s.phase == "TRANSIT"]
    se = [s for s in samples if s.phase == "SEARCH"]
    assert tr and se
    assert math.hypot(se[0].north_m - 5.0, se[0].east_m - 3.0) < 0.7


def test_wide_cast_then_fallback():
    plume = ConePlume()
    brief = lambda t, p: plume(t, p) if t < 6.0 else 0.0  # noqa: E731
    m = mission(
        plume_lost={
            "after_s": 3.0,
            "action": "wide_cast",
            "wide_cast": {"leg_s": 2.0, "max_s": 10.0, "then": "land"},
        }
    )
    out, v, r, events, samples = fly(m, odour=brief)
    wc = [s for s in samples if s.phase == "WIDE_CAST"]
    assert wc and out.outcome == "plume_lost" and out.action == "land"
    # Wide casting is crosswind (east-west here) and alternates sides.
    e = np.array([s.cmd_e_m_s for s in wc])
    assert (e > 0.1).any() and (e < -0.1).any()
    assert np.abs([s.cmd_n_m_s for s in wc]).max() < 1e-9


def test_rules_units():
    fence = Geofence(radius_m=10.0, margin_m=1.0, brake_time_s=1.0)
    # At the fence margin moving outward: outward part removed, tangential kept.
    vn, ve = clamp_to_geofence((9.0, 0.0), (1.0, 0.5), (0.0, 0.0), fence)
    assert vn == pytest.approx(0.0) and ve == pytest.approx(0.5)
    # Inward untouched; 4 m from the margin at 1 s brake time: up to 4 m/s outward.
    assert clamp_to_geofence((5.0, 0.0), (-1.0, 0.0), (0, 0), fence) == (-1.0, 0.0)
    assert clamp_to_geofence((5.0, 0.0), (6.0, 0.0), (0, 0), fence)[0] == pytest.approx(4.0)
    assert altitude_hold_down_m_s(-1.0, 2.0) < 0  # too low: climb (negative down)
    assert altitude_hold_down_m_s(-3.0, 2.0) > 0
    wc = WideCast(WideCastConfig(leg_s=2.0, growth=2.0, speed_m_s=1.0), 0.0)
    # Wind to the north: crosswind is east/west; legs end at 1, 1+4, 5+8 s.
    assert wc.velocity(0.5, (1.0, 0.0))[1] == pytest.approx(1.0)
    assert wc.velocity(1.5, (1.0, 0.0))[1] == pytest.approx(-1.0)
    assert wc.velocity(5.5, (1.0, 0.0))[1] == pytest.approx(1.0)
    assert Action("rtl") is Action.RTL and Arrival().max_upwind_of_last_detection_m > 0


def test_example_script_parts_fly_a_mission():
    """missions/example_script.py scripts a mission from the public parts: run its sweep and
    the stock search on the fake vehicle."""
    from plume_pilot.mission import MissionEnd

    mod = _example_script()
    # Start 8 m to the side, outside the plume: the sweep must find it first.
    v = FakeVehicle(ConePlume(), wind_const, start_ned_m=(0.0, 8.0, 0.0))
    events = []
    r = MissionRunner(mission(max_mission_time_s=60), v, on_event=lambda t, s: events.append(s))
    r.preflight()
    r.take_off()
    assert r.tel.odour < r.detector.threshold
    mod.sweep_until_odour(r, WideCastConfig(leg_s=4.0, growth=1.5, speed_m_s=0.8, max_s=60.0))
    assert any("handing over" in e for e in events)
    assert r.tel.odour >= r.detector.threshold and r.tel.position_ned_m[1] < 7.0
    with pytest.raises(MissionEnd) as end:
        r.search()
    assert r.navigator.counters()["detections"][0] >= 1
    r.finish(end.value.action)
    assert not v.armed


def test_guided_takeoff_flies_and_takeover_during_it_is_hands_off():
    # ArduPilot style: armed in GUIDED and climbing in it. A mission flies normally...
    out, v, *_ = fly(mission(), guided_takeoff=True)
    assert out.outcome == "arrived"
    # ...but the RC pilot switching to LOITER mid-climb has taken over: nothing more is
    # commanded (no re-entry into GUIDED, no land on a take-off timeout).
    out, v, r, events, _ = fly(
        mission(), guided_takeoff=True, faults=FakeFaults(mode_takeover=(2.0, Mode.HOLD))
    )
    assert out.outcome == "mode_changed", events[-3:]
    assert v.mode is Mode.HOLD and v.armed and not v.streaming
    assert not [c for c in v.commands if c[0] >= 2.0]


def test_ctrl_c_racing_a_takeover_does_not_grab_control():
    # Ctrl-C arrives just as the RC pilot takes over: the hands-off end stays hands off
    # (stop() turns an end action into a hold, but must not invent one).
    m = mission()
    v = FakeVehicle(ConePlume(), wind_const, faults=FakeFaults(mode_takeover=(8.0, Mode.MANUAL)))
    r = MissionRunner(m, v, on_event=lambda t, s: r.stop() if s.startswith("END mode_changed") else None)
    out = r.run()
    assert out.outcome == "mode_changed" and out.action is None
    assert v.mode is Mode.MANUAL and not [c for c in v.commands if c[0] >= 8.0]


def test_log_callback_failure_holds_and_ends_with_exit_3():
    # A local failure mid-search (the log disk filling up): warned once, the vehicle held
    # (not left in offboard flying the last setpoint), a clear end, no exception.
    calls = []

    def on_sample(s):
        calls.append(s.t_s)
        if s.t_s >= 8.0:
            raise OSError(28, "No space left on device")

    v = FakeVehicle(ConePlume(), wind_const)
    events = []
    r = MissionRunner(mission(), v, on_sample=on_sample, on_event=lambda t, s: events.append(s))
    out = r.run()
    assert out.outcome == "vehicle_error" and out.exit_code == 3 and out.action == "hold"
    assert "flight log write failed" in out.reason and "No space left on device" in out.reason
    assert "log_write_failed" in out.failsafes
    assert sum("WARNING flight log write failed" in e for e in events) == 1
    assert v.mode is Mode.HOLD and not v.streaming and v.armed
    assert not [sp for sp in v.setpoints if sp[0] > 8.0 + 1e-6]
    assert len([t for t in calls if t >= 8.0]) == 1  # no more writes after the failure


@pytest.mark.parametrize("where", ["wait_until", "telemetry"])
def test_backend_log_write_failure_holds_and_ends_with_exit_3(where):
    from plume_pilot.vehicle.base import LogWriteFailed

    v = FakeVehicle(ConePlume(), wind_const)
    orig = getattr(v, where)
    failed = []

    def failing(*a, **kw):
        tel = orig(*a, **kw)
        if v.t_s >= 8.0 and not failed:  # the tlog's disk fills once; reception goes on
            failed.append(v.t_s)
            raise LogWriteFailed("tlog: [Errno 28] No space left on device")
        return tel

    setattr(v, where, failing)
    events = []
    out = MissionRunner(mission(), v, on_event=lambda t, s: events.append(s)).run()
    assert failed
    assert out.outcome == "vehicle_error" and out.exit_code == 3 and out.action == "hold"
    assert out.reason.startswith("flight log write failed") and "tlog" in out.reason
    assert sum("WARNING flight log write failed" in e for e in events) == 1
    assert v.mode is Mode.HOLD and not v.streaming and v.armed


def test_log_failure_before_take_off_ends_without_arming_or_holding():
    from plume_pilot.vehicle.base import LogWriteFailed

    # The tlog fails while arming is still being retried (autopilot not ready until 3 s).
    v = FakeVehicle(ConePlume(), wind_const, faults=FakeFaults(not_ready_until_s=3.0))
    orig = v.wait_until

    def wait(t, timeout_s):
        tel = orig(t, timeout_s)
        if tel.t_s >= 1.0:
            raise LogWriteFailed("tlog: [Errno 5] Input/output error")
        return tel

    v.wait_until = wait
    out = MissionRunner(mission(), v, on_event=lambda t, s: None).run()
    assert out.outcome == "vehicle_error" and out.exit_code == 3 and out.action is None
    assert not v.armed and all(c[1] == "arm" for c in v.commands)


def test_unexpected_error_in_flight_holds_before_raising():
    # A bug (here in the vehicle backend's peak query): not hidden, but the vehicle is not
    # left in offboard flying the last setpoint.
    v = FakeVehicle(ConePlume(), wind_const)
    orig = v.odour_peak_since

    def broken(t_s):
        if v.t_s >= 8.0:
            raise RuntimeError("bug")
        return orig(t_s)

    v.odour_peak_since = broken
    r = MissionRunner(mission(), v, on_event=lambda t, s: None)
    with pytest.raises(RuntimeError):
        r.run()
    assert v.mode is Mode.HOLD and not v.streaming and v.armed


def _example_script():
    return load_script("missions/example_script.py", "example_script")


def test_example_script_runner_and_bad_input(tmp_path, capsys):
    mod = _example_script()
    # The scripted runner is the stock one (outcome, end action, exit code) plus the sweep.
    v = FakeVehicle(ConePlume(), wind_const, start_ned_m=(0.0, 8.0, 0.0))
    events = []
    r = mod.SweepFirstRunner(mission(max_mission_time_s=60), v, on_event=lambda t, s: events.append(s))
    out = r.run()
    assert any("handing over" in e for e in events)
    assert r.navigator.counters()["detections"][0] >= 1  # the navigator searched after the sweep
    assert out.exit_code == out.outcome.exit_code and out.action == "land" and not v.armed
    # A bad mission file: exit 2 naming the file and key, no traceback, nothing connected.
    bad = tmp_path / "bad.yaml"
    bad.write_text("strategy:\n  ground_sped_m_s: 1.0\n")
    assert mod.main(["--mission", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "strategy.ground_sped_m_s" in err and "Traceback" not in err
    assert mod.main(["--connect", "carrier-pigeon://coop:1"]) == 2


def test_example_sweep_ignores_a_stale_reading():
    # The odour sensor reads high once, then falls silent: a stale reading is no detection.
    mod = _example_script()
    once = lambda t, p: 10.0 if t < 0.2 else None  # noqa: E731
    v = FakeVehicle(once, wind_const)
    r = MissionRunner(mission(max_mission_time_s=40), v, on_event=lambda t, s: None)
    r.preflight()
    r.take_off()
    from plume_pilot.mission import MissionEnd

    with pytest.raises(MissionEnd) as end:
        mod.sweep_until_odour(r, WideCastConfig(leg_s=4.0, max_s=10.0, then="land"))
    assert end.value.outcome == "plume_lost"


def test_stop_before_take_off_never_arms():
    # Ctrl-C before the flight got going (e.g. while connecting): do not arm or take off.
    v = FakeVehicle(ConePlume(), wind_const, faults=FakeFaults(not_ready_until_s=0.0))
    r = MissionRunner(mission(), v, on_event=lambda t, s: None)
    r.stop()
    out = r.run()
    assert out.outcome == "interrupted" and out.exit_code == 130
    assert not v.commands and not v.armed


def test_stale_position_holds_instead_of_flying_on_it():
    # The position estimate stops updating mid-search: the geofence clamp would work from
    # a stale position, so the pilot hands over to the autopilot (hold) instead.
    out, v, r, events, samples = fly(mission(), faults=FakeFaults(position_lost_after_s=8.0))
    assert out.outcome == "vehicle_error" and out.exit_code == 3 and "position" in out.reason
    assert "position_stale" in out.failsafes and out.action == "hold"
    assert v.mode is Mode.HOLD and not v.streaming
    assert not [sp for sp in v.setpoints if sp[0] > 9.5]


def test_link_timeout_is_the_configured_one():
    # A 4 s gap on a link configured to tolerate 6 s is not a link loss (the backend's own
    # link_ok flag has a fixed limit; the mission's timeout decides).
    m = mission(failsafes={"link_timeout_s": 6.0})
    out, v, r, events, _ = fly(m, faults=FakeFaults(link_drop=(8.0, 4.0)))
    assert "link_lost" not in out.failsafes and not any("LINK LOST" in e[1] for e in events)
    # ...and a longer one is.
    out, v, r, events, _ = fly(m, faults=FakeFaults(link_drop=(8.0, 8.0)))
    assert "link_lost" in out.failsafes
    # The pilot stopped streaming once the gap reached the configured 6 s.
    last = max(t for t, _ in v.setpoints if t < 16.0)
    assert 8.0 + 6.0 - 0.2 <= last <= 8.0 + 6.0 + 0.2


def test_transit_outside_the_take_off_fence_refused_before_arming():
    # The fence is centred on the take-off point (known only once connected): a transit
    # waypoint beyond it can never be reached, so do not take off for it.
    m = mission(transit={"north_m": 60.0, "east_m": 0.0})
    out, v, r, events, _ = fly(m)
    assert out.outcome == "geofence" and "transit" in out.reason and "not taking off" in out.reason
    assert not v.commands and not v.armed
    # On the fence's inner edge (radius - margin) is still allowed: start (0, 0.5), 49 m.
    out, v, *_ = fly(
        mission(max_mission_time_s=40, transit={"north_m": 49.0, "east_m": 0.5, "speed_m_s": 5.0}),
        odour=lambda t, p: 0.0,
    )
    assert out.outcome == "max_time" and not v.armed


def test_ardupilot_loiter_after_link_loss_is_not_taken_back():
    # ArduPilot's own reaction to lost setpoints is to stop in GUIDED; LOITER after a link
    # loss is the RC pilot's doing, so the pilot must not resume (PX4's Hold is resumable).
    from plume_pilot.vehicle.base import Autopilot

    m = mission(failsafes={"link_timeout_s": 1.0})
    v = FakeVehicle(
        ConePlume(),
        wind_const,
        start_ned_m=(0.0, 0.5, 0.0),
        guided_takeoff=True,
        offboard_loss_s=1e9,
        faults=FakeFaults(link_drop=(8.0, 4.0), mode_takeover=(10.0, Mode.HOLD)),
    )
    v.autopilot = Autopilot.ARDUPILOT
    out = MissionRunner(m, v, on_event=lambda t, s: None).run()
    assert out.outcome == "link_lost" and "not taking it back" in out.reason
    assert v.mode is Mode.HOLD and not [c for c in v.commands if c[0] >= 8.0]
