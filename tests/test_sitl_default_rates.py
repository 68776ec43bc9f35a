"""Default stream rates: the SITL's one table (``telemetry_rates: sitl``, the default, on which
every lockstep flight and campaign was measured) or each flavour's own (``flavour``): PX4's
onboard link (mavlink_main.cpp streams_mode_onboard) and ArduCopter's SRx_ defaults of 0,
nothing but the heartbeat until a client asks. Counted in exact sim time (in process)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

from plume_common.errors import ParameterError
from sim.sitl.default_rates import ARDUCOPTER_RATES_HZ, PX4_ONBOARD_RATES_HZ, SITL_RATES_HZ

M = mavlink
KINDS = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED",
         "GLOBAL_POSITION_INT", "GPS_RAW_INT", "HOME_POSITION", "BATTERY_STATUS", "WIND_COV",
         "WIND", "MISSION_CURRENT")  # fmt: skip


def rates(h: Harness, seconds: float = 6.0) -> dict[str, float]:
    """Messages per sim second of each kind over ``seconds`` after the first 2 s."""
    h.run(2.0)
    t0 = h.ap.t_s
    h.run(seconds)
    out = {}
    for kind in KINDS:
        n = sum(1 for t, _ in h.messages(kind) if t0 - 1e-9 <= t < t0 + seconds - 1e-9)
        out[kind] = n / seconds
    out["ODOR"] = (
        sum(1 for t, m in h.messages("NAMED_VALUE_FLOAT") if t0 - 1e-9 <= t < t0 + seconds - 1e-9) / seconds
    )
    return out


def test_px4_onboard_link_rates():
    got = rates(Harness(scenario(telemetry_rates="flavour"), flavour="px4"))
    for kind, hz in PX4_ONBOARD_RATES_HZ.items():
        if kind == "GPS_GLOBAL_ORIGIN":
            continue  # a 1 Hz slot that sends on a change only (tests/test_sitl_gps_origin.py)
        assert got[kind] == pytest.approx(hz, rel=0.05, abs=0.2), kind
    assert got["ATTITUDE"] == pytest.approx(100.0, rel=0.02)  # every 10 ms step
    assert got["GLOBAL_POSITION_INT"] == pytest.approx(50.0, rel=0.02)
    assert got["LOCAL_POSITION_NED"] == pytest.approx(30.0, rel=0.02)
    assert got["WIND"] == 0.0 and got["MISSION_CURRENT"] == pytest.approx(1.0)
    assert got["ODOR"] == pytest.approx(20.0, rel=0.05)  # the sensor's own rate


def test_arducopter_sends_only_the_heartbeat_until_asked():
    h = Harness(scenario(telemetry_rates="flavour"), flavour="ardupilot")
    got = rates(h)
    assert ARDUCOPTER_RATES_HZ == {"HEARTBEAT": 1.0}
    assert got["HEARTBEAT"] == pytest.approx(1.0)
    assert all(got[k] == 0.0 for k in KINDS if k != "HEARTBEAT"), got
    assert got["ODOR"] == pytest.approx(20.0, rel=0.05)  # pushed by the sensor, not a stream
    # Asked: the SRx_ group, or one message; 0 ("the default") is off again.
    h.send(h.cli.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_POSITION, 10, 1))
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 500_000) == 0
    got = rates(h)
    assert got["LOCAL_POSITION_NED"] == pytest.approx(10.0) and got["GLOBAL_POSITION_INT"] == pytest.approx(
        10.0
    )
    assert got["EXTENDED_SYS_STATE"] == pytest.approx(2.0) and got["ATTITUDE"] == 0.0
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0) == 0
    assert rates(h)["LOCAL_POSITION_NED"] == 0.0


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_the_default_is_still_the_sitl_table(flavour):
    assert scenario().telemetry_rates == "sitl"
    got = rates(Harness(flavour=flavour))
    for kind, hz in SITL_RATES_HZ.items():
        assert got[kind] == pytest.approx(hz, rel=0.05, abs=0.2), kind
    wind = "WIND_COV" if flavour == "px4" else "WIND"
    assert got[wind] == pytest.approx(scenario().sensors.wind_rate_hz, rel=0.05)


def test_a_bad_choice_is_named():
    with pytest.raises(ParameterError, match="telemetry_rates"):
        scenario(telemetry_rates="px4")


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_the_pilot_flies_on_the_flavours_own_rates(tmp_path, flavour):
    """Lockstep, the pymavlink pilot against each flavour's own defaults: on ArduCopter it
    gets no position until it asks (its connect asks for what is missing), on PX4 the onboard
    link's 100 Hz ATTITUDE and 50 Hz GLOBAL_POSITION_INT come on top. Both take off, search
    and land as on the SITL's table."""
    import yaml

    from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO
    from plume_pilot.mission import load_mission
    from plume_pilot.testing import fly_against_sitl, start_sitl

    sc = yaml.safe_load(DEMO_SCENARIO.read_text())
    sc.update({"telemetry_rates": "flavour", "vehicle_start_ned_m": [0.2, 8.0, 0.0]})
    sp = tmp_path / "scenario.yaml"
    sp.write_text(yaml.safe_dump(sc))
    m = yaml.safe_load(DEMO_MISSION.read_text())
    m["max_mission_time_s"] = 40.0
    mp = tmp_path / "mission.yaml"
    mp.write_text(yaml.safe_dump(m))
    with start_sitl(sp, autopilot=flavour, seed=3, workdir=tmp_path / "sitl", duration_s=200.0) as sitl:
        report = fly_against_sitl(load_mission(mp), sitl, log_dir=tmp_path / "log")
    s, final = report.summary, report.final
    assert s["outcome"] in ("arrived", "max_time", "plume_lost") and s["times_s"]["search"] is not None, s
    assert final["landed"] and not final["failsafes"] and final["closest_approach_m"] < 8.0
    assert any(e["event"] == "liftoff" for e in report.truth_events)
