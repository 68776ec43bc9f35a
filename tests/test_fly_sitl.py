"""End to end against the bundled SITL (PX4 and ArduPilot flavours), judged by the SITL's
ground truth, not by the pilot's own word. Each test starts a lockstep SITL through the
package's pytest plugin (the ``sitl_factory`` fixture: a free loopback port, stopped after
the test) and flies against it with :func:`plume_pilot.testing.fly_against_sitl`, so a
loaded machine slows a flight down but never changes it; faults come from the scenario's
``faults:``. Short scenarios keep these fast."""

from __future__ import annotations

import copy
import csv
import json
import math
import signal
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil
from sitl_util import assert_resumed_after_link_drop, ev, signal_once_offboard, start_fly

from plume_common import dataconf
from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO
from plume_pilot.mission import MissionRunner, load_mission
from plume_pilot.testing import fly_against_sitl
from sim.plume import reference_threshold
from sim.sitl.scenario import Scenario

# Backstop: the SITL exits by itself after this much sim time; the search to arrival gets
# the demo mission's whole max_mission_time_s (400 s) and a margin.
DURATION_S = 200.0
SEARCH_DURATION_S = 450.0


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


# Closer than the demo (8 m downwind) and short: the failsafe tests need a flight, not a search.
SCENARIO = _merge(yaml.safe_load(DEMO_SCENARIO.read_text()), {"vehicle_start_ned_m": [0.2, 8.0, 0.0]})
MISSION = yaml.safe_load(DEMO_MISSION.read_text())


def write_files(tmp: Path, scenario: dict | None = None, mission: dict | None = None) -> tuple[Path, Path]:
    """The scenario and mission files; the mission states the SITL world's detection
    threshold (as the demo fills it in), so ``plume-pilot fly`` can fly it too."""
    sp, mp = tmp / "scenario.yaml", tmp / "mission.yaml"
    sp.write_text(yaml.safe_dump(_merge(SCENARIO, scenario or {})))
    threshold = reference_threshold(dataconf.load(Scenario, sp).world.plume)
    base = _merge(MISSION, {"sensor": {"threshold": threshold}})
    mp.write_text(yaml.safe_dump(_merge(base, mission or {})))
    return sp, mp


class _Result:
    """What the tests read of a flight: the summary (``summary.json``'s), or for a scripted
    runner the runner's result as a summary's outcome and exit code."""

    def __init__(self, report) -> None:
        r = report.result
        self.summary = report.summary or {"outcome": r.outcome.value, "exit_code": r.exit_code}


def fly(
    sitl_factory,
    tmp: Path,
    *,
    scenario=None,
    mission=None,
    autopilot="px4",
    seed=0,
    stop_at_s=None,
    duration_s=DURATION_S,
):
    """Fly the mission against a lockstep SITL of the scenario; logs (trajectory.csv,
    summary.json, flight.tlog) in ``tmp``. ``stop_at_s``: the in-process Ctrl-C at that
    vehicle time (the runner's stop(), from its own sample stream: exact in lockstep)."""
    sp, mp = write_files(tmp, scenario, mission)
    sitl = sitl_factory(sp, autopilot=autopilot, seed=seed, duration_s=duration_s)
    runner = None
    if stop_at_s is not None:

        def runner(m, vehicle):
            def on_sample(s) -> None:
                if s.t_s >= stop_at_s:
                    r.stop()

            r = MissionRunner(m, vehicle, on_sample=on_sample, on_event=lambda t, text: None)
            return r

    report = fly_against_sitl(load_mission(mp), sitl, log_dir=tmp, runner=runner)
    assert report.final is not None, sitl.log_path.read_text()
    return _Result(report), report.truth_states, report.truth_events, report.final


def csv_rows(tmp: Path) -> list[dict]:
    return list(csv.DictReader(open(tmp / "trajectory.csv")))


def closest_during(states, t_end_s) -> float:
    return min(math.hypot(*s["plume_xy_m"]) for s in states if s["t_s"] <= t_end_s)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_reaches_source(sitl_factory, tmp_path, autopilot):
    res, states, events, final = fly(
        sitl_factory, tmp_path, autopilot=autopilot, seed=3, duration_s=SEARCH_DURATION_S
    )
    s = res.summary
    assert s["outcome"] == "arrived", s["reason"]
    # The truth: the vehicle came within the scenario's widest success radius of the source
    # during the search, and the autopilot never had to fail over.
    assert closest_during(states, s["times_s"]["end"]) <= max(SCENARIO["radii_m"])
    assert not final["failsafes"]
    assert final["landed"]
    # Arrival by the upwind edge: re-entries confirmed it, the estimate is near the source
    # and the vehicle landed at the estimate, not upwind of the source. The estimate is in
    # the autopilot's local NED (origin at the start); the source and the truth's final
    # position are in the scenario's NED (the source at its origin).
    est = s["source_estimate"]
    assert est["n_reentries"] >= MISSION["arrival"]["min_reentries"] and est["uncertainty_m"] > 0
    start = SCENARIO["vehicle_start_ned_m"]
    en, ee = est["north_m"] + start[0], est["east_m"] + start[1]
    assert math.hypot(en, ee) <= 2.0, est
    fn, fe = final["final_ned_m"][:2]
    assert math.hypot(fn - en, fe - ee) <= 1.0
    assert s["setpoint_stream"]["min_rate_1s_hz"] >= 10
    # The autopilot's side: it received what was sent, >= 10 per second of vehicle time.
    sent, span = s["setpoint_stream"]["setpoints_sent"], s["setpoint_stream"]["stream_vehicle_s"]
    assert final["counters"]["rx_setpoint"] >= 0.98 * sent and sent >= 10 * span
    # The logs agree with each other and with the tlog.
    rows = csv_rows(tmp_path)
    assert len(rows) == s["samples"]
    assert float(rows[-1]["t_s"]) == pytest.approx(s["times_s"]["log_last"], abs=1e-3)
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    pos = {}
    n_sp = 0
    while (m := log.recv_match()) is not None:
        if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
            pos[m.time_boot_ms] = (m.x, m.y, m.z)
        elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            n_sp += 1
    assert n_sp == s["setpoint_stream"]["setpoints_sent"]
    t_tlog = sorted(pos)
    assert t_tlog[0] / 1000 <= s["times_s"]["start"] + 0.5 and t_tlog[-1] / 1000 >= s["times_s"]["end"]
    checked = 0
    for r in rows[::25]:
        ms = round(float(r["pos_t_s"]) * 1000)
        if ms in pos:
            assert (float(r["north_m"]), float(r["east_m"])) == pytest.approx(pos[ms][:2], abs=1e-3)
            checked += 1
    assert checked >= 5
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["outcome"] == "arrived" and saved["exit_code"] == 0


def test_odour_silent(sitl_factory, tmp_path):
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        scenario={"faults": {"odour_silent_after_s": 12.0}},
        mission={
            "max_mission_time_s": 35.0,
            "plume_lost": {"after_s": 8.0, "action": "land"},
        },
    )
    s = res.summary
    assert "odour_stale" in s["failsafes"]
    rows = csv_rows(tmp_path)
    assert not [r for r in rows if float(r["t_s"]) > 13.5 and r["detected"] == "True"]
    assert s["outcome"] in ("plume_lost", "max_time") and s["exit_code"] == 1
    assert final["landed"] and not final["failsafes"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_wind_missing_holds(sitl_factory, tmp_path, autopilot):
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        autopilot=autopilot,
        scenario={"faults": {"wind_silent_after_s": 10.0}},
        mission={"max_mission_time_s": 30.0},
    )
    s = res.summary
    assert "wind_missing" in s["failsafes"]
    rows = [r for r in csv_rows(tmp_path) if 14.0 < float(r["t_s"]) < 29.0]
    assert rows and all(r["phase"] == "WIND_HOLD" for r in rows)
    still = [st for st in states if 16.0 < st["t_s"] < 29.0]
    assert still and max(math.hypot(*st["vel_ned_m_s"][:2]) for st in still) < 0.1
    assert s["outcome"] == "max_time" and final["landed"] and not final["failsafes"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_link_drop_and_restore(sitl_factory, tmp_path, autopilot):
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        autopilot=autopilot,
        scenario={"faults": {"link_drop": {"start_s": 12.0, "duration_s": 5.0}}},
        mission={"max_mission_time_s": 35.0, "failsafes": {"link_timeout_s": 1.5}},
    )
    s = res.summary
    assert "link_lost" in s["failsafes"]
    assert_resumed_after_link_drop(events, csv_rows(tmp_path), autopilot)
    assert s["outcome"] in ("max_time", "arrived", "plume_lost")
    assert final["landed"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_offboard_refused(sitl_factory, tmp_path, autopilot):
    res, states, events, final = fly(
        sitl_factory, tmp_path, autopilot=autopilot, scenario={"faults": {"refuse_offboard": True}}
    )
    s = res.summary
    assert s["exit_code"] == 3 and s["outcome"] in ("command_rejected", "arming_denied")
    assert not ev(events, "mode_change", to="OFFBOARD") and not ev(events, "mode_change", to="GUIDED")
    assert not ev(events, "armed") or not ev(events, "mode_change", cause="command")


def test_arming_denied(sitl_factory, tmp_path):
    res, states, events, final = fly(sitl_factory, tmp_path, scenario={"faults": {"deny_arming": True}})
    assert res.summary["outcome"] == "arming_denied" and res.summary["exit_code"] == 3
    assert not ev(events, "armed") and not ev(events, "liftoff")


@pytest.mark.parametrize("autopilot,mode", [("px4", "POSCTL"), ("ardupilot", "LOITER")])
def test_mode_taken_over(sitl_factory, tmp_path, autopilot, mode):
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        autopilot=autopilot,
        scenario={"faults": {"mode_takeover": {"at_s": 14.0, "mode": mode}}},
    )
    s = res.summary
    assert s["outcome"] == "mode_changed" and s["exit_code"] == 1
    # Not fought: no commanded mode change after the takeover, and the stream stopped.
    t_take = ev(events, "mode_takeover")[0]["t_s"]
    assert not [e for e in ev(events, "mode_change", cause="command") if e["t_s"] > t_take]
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    last_sp = 0
    while (m := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        last_sp = m.time_boot_ms / 1000
    assert last_sp <= t_take + 0.5
    assert final["armed"] and not final["landed"]  # still flying, in the RC pilot's hands


def test_geofence_breach(sitl_factory, tmp_path):
    # The fence is centred 2.5 m downwind (east) of the start, so its edge is 0.5 m upwind of
    # the vehicle: the navigator's first upwind surge (or any cast) flies into it. Setpoints
    # are clamped at the fence, but with no margin and an abrupt clamp the vehicle's inertia
    # carries it out: a breach -> land. (A transit beyond the fence is refused before take-off.)
    # The mission's centre is local NED (origin at the start); the truth's is the scenario's.
    start = SCENARIO["vehicle_start_ned_m"]
    centre = (0.0, 2.5)
    centre_truth = (start[0] + centre[0], start[1] + centre[1])
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        mission={
            "geofence": {
                "radius_m": 3.0,
                "center_ned_m": list(centre),
                "margin_m": 0.0,
                "brake_time_s": 0.05,
                "action": "land",
            }
        },
    )
    s = res.summary
    assert s["outcome"] == "geofence" and s["end_action"] == "land" and s["exit_code"] == 1, s["reason"]
    assert ev(events, "mode_change", to="AUTO.LAND") and final["landed"]
    # The pilot's position estimate left the fence; the truth agrees it reached the fence
    # (to the estimate's noise) and was not flown through it (clamped).
    est = [
        math.hypot(float(r["north_m"]) - centre[0], float(r["east_m"]) - centre[1])
        for r in csv_rows(tmp_path)
    ]
    assert max(est) > 3.0
    t_end = s["times_s"]["end"]
    r = [
        math.hypot(st["ned_m"][0] - centre_truth[0], st["ned_m"][1] - centre_truth[1])
        for st in states
        if st["t_s"] <= t_end
    ]
    assert 2.8 < max(r) < 3.5


def test_low_battery_returns(sitl_factory, tmp_path):
    res, states, events, final = fly(
        sitl_factory,
        tmp_path,
        scenario={"battery": {"start_pct": 45.0, "drain_pct_per_s": 1.0, "low_pct": 20.0}},
        mission={"battery": {"low_pct": 35.0, "action": "rtl"}},
    )
    s = res.summary
    assert s["outcome"] == "low_battery" and s["end_action"] == "rtl" and s["exit_code"] == 1
    assert ev(events, "mode_change", to="AUTO.RTL", cause="command")
    assert s["times_s"]["end"] < 15.0


def test_stop_in_process_holds(sitl_factory, tmp_path):
    res, states, events, final = fly(sitl_factory, tmp_path, stop_at_s=12.0)
    s = res.summary
    assert s["outcome"] == "interrupted" and s["exit_code"] == 130
    assert ev(events, "mode_change", to="AUTO.LOITER", cause="command")
    assert final["armed"] and not final["failsafes"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_cli(sitl_factory, tmp_path, sig):
    """``plume-pilot fly --lockstep`` as a subprocess against a lockstep SITL, SIGINT (Ctrl-C)
    or SIGTERM (a service manager) once it flies offboard: hold, exit 130, logs written."""
    sp, mp = write_files(tmp_path)
    sitl = sitl_factory(sp, duration_s=DURATION_S)
    fly_p = start_fly(
        "--connect", sitl.url, "--lockstep", "--mission", str(mp), "--log", str(tmp_path / "log")
    )
    try:
        out, status = signal_once_offboard(fly_p, sig)
    finally:
        if fly_p.poll() is None:
            fly_p.kill()
            fly_p.wait()
        sitl.stop()
    assert fly_p.returncode == 130, status
    assert "interrupted" in out
    truth = sitl.truth()
    assert ev(truth.events, "mode_change", to="AUTO.LOITER", cause="command")
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["outcome"] == "interrupted"
    log = mavutil.mavlink_connection(str(tmp_path / "log" / "flight.tlog"))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_ACK"} <= types
    rows = csv_rows(tmp_path / "log")
    assert rows and rows[-1]["mode"] == "AUTO.LOITER"
