"""Failure injection beyond the GPS: PX4's MAV_CMD_INJECT_FAILURE for the battery, motors,
barometer and magnetometer (sim/sitl/failure_units.py) and ArduPilot's SIM_BATT_VOLTAGE /
SIM_RC_FAIL parameters (sim/sitl/sim_failures.py): the answer, the telemetry, the mode, the
recovery (sim/sitl/CONTRACT.md "Failure injection: other units", "ArduPilot SIM_
parameters"). In process, pymavlink messages, exact sim time."""

from __future__ import annotations

import math
import signal

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, UdpClient, read_truth, scenario

INJECT = mavlink.MAV_CMD_INJECT_FAILURE
ACCEPTED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED
OK, OFF = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF
STUCK, WRONG = mavlink.FAILURE_TYPE_STUCK, mavlink.FAILURE_TYPE_WRONG
BATTERY, MOTOR = mavlink.FAILURE_UNIT_SYSTEM_BATTERY, mavlink.FAILURE_UNIT_SYSTEM_MOTOR
BARO, MAG = mavlink.FAILURE_UNIT_SENSOR_BARO, mavlink.FAILURE_UNIT_SENSOR_MAG
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


def _battery_mv(h: Harness, since_s: float) -> tuple[int, int]:
    """The newest BATTERY_STATUS after ``since_s``: (cell 0 mV, remaining %)."""
    got = h.messages("BATTERY_STATUS", since_s)
    assert got, "no BATTERY_STATUS"
    msg = got[-1][1]
    return msg.voltages[0], msg.battery_remaining


def _param_set(h: Harness, name: str, value: float) -> None:
    h.send(h.cli.param_set_encode(1, 1, name.encode(), value, REAL32))


# ---------------------------------------------------------------------- PX4: battery
def test_px4_battery_off_reads_empty_and_with_com_low_bat_act_0_only_warns_then_ok_restores():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    empty_mv = round(h.ap.scenario.battery.voltage_empty_v * 1000)
    mv0, pct0 = _battery_mv(h, 0.0)
    assert mv0 > empty_mv and pct0 > 90
    assert h.command(INJECT, BATTERY, OFF) == ACCEPTED
    t_off = h.ap.t_s
    h.run(3.0)
    assert _battery_mv(h, t_off + 0.1) == (empty_mv, 0)
    assert [e["action"] for e in h.events("battery_failsafe")] == [0]  # Warning
    assert h.ap.mode.label == "AUTO.LOITER" and h.ap.in_air
    assert h.command(INJECT, BATTERY, OK) == ACCEPTED
    t_ok = h.ap.t_s
    h.run(3.0)
    mv, pct = _battery_mv(h, t_ok + 0.1)
    assert mv > empty_mv and pct > 90
    assert [e["failure"] for e in h.events("failure_injected")] == ["off", "ok"]


@pytest.mark.parametrize("act, mode", [(1, "AUTO.RTL"), (2, "AUTO.LAND"), (3, "AUTO.LAND")])
def test_px4_battery_off_fails_safe_by_com_low_bat_act_after_the_hold(act, mode):
    h = Harness(scenario(), "px4")
    assert h.ap.params.set("COM_LOW_BAT_ACT", act)[0]
    h.arm_and_takeoff()
    assert h.command(INJECT, BATTERY, OFF) == ACCEPTED
    t_off = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LOITER" and h.events("battery_failsafe"), 0.5)
    assert "Failsafe activated: entering Hold for 5 seconds" in h.ap.statustexts
    assert h.run_until(lambda: h.ap.mode.label == mode, 6.0)
    assert h.ap.t_s - t_off == pytest.approx(5.0, abs=0.05)  # COM_FAIL_ACT_T
    assert h.command(INJECT, BATTERY, OK) == ACCEPTED
    h.run(1.0)
    assert h.ap.mode.label == mode  # the failsafe is not undone


def test_px4_battery_failsafe_without_hold_lands_at_once_and_only_in_the_air():
    h = Harness(scenario(), "px4")
    assert h.ap.params.set("COM_LOW_BAT_ACT", 2)[0]
    assert h.ap.params.set("COM_FAIL_ACT_T", 0.0)[0]
    assert h.command(INJECT, BATTERY, OFF) == ACCEPTED  # on the ground, disarmed
    h.run(2.0)
    assert h.events("battery_failsafe") == [] and not h.ap.armed
    assert h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    alt = h.ap.scenario.home.alt_m + 2.0
    nan = math.nan
    assert (
        h.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, alt) == ACCEPTED
    )  # not refused (a deviation)
    assert h.run_until(lambda: h.ap.in_air, 2.0)
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LAND", 0.1)  # COM_FAIL_ACT_T 0: no Hold
    assert "Failsafe activated" in h.ap.statustexts
    assert h.run_until(lambda: not h.ap.armed, 20.0)


@pytest.mark.parametrize("ftype, instance", [(STUCK, 0), (WRONG, 0), (99, 0), (OFF, 1), (OK, 2)])
def test_px4_battery_types_and_instances_it_does_not_handle_are_unsupported(ftype, instance):
    h = Harness(scenario(), "px4")
    assert h.command(INJECT, BATTERY, ftype, instance) == UNSUPPORTED
    assert not h.ap.battery.forced_empty and h.events("failure_injected") == []


# ---------------------------------------------------------------------- PX4: motors, sensors
def test_px4_motor_failure_is_accepted_but_only_reports_change_so_the_vehicle_flies_on():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    alt0 = -h.ap.pos[2]
    assert h.command(INJECT, MOTOR, OFF, 1) == ACCEPTED
    assert h.command(INJECT, MOTOR, WRONG, 0) == ACCEPTED
    assert h.command(INJECT, MOTOR, OFF, 12) == ACCEPTED  # out of range: accepted, no change
    units = h.ap.failures.units
    assert units.motors_off == 0b1 and units.motors_wrong == 0xFF
    h.run(5.0)
    assert h.ap.armed and h.ap.mode.label == "AUTO.LOITER"
    assert -h.ap.pos[2] == pytest.approx(alt0, abs=0.1)
    assert h.command(INJECT, MOTOR, OK, 9) == UNSUPPORTED  # ok needs 0 or 1..8
    assert h.command(INJECT, MOTOR, STUCK, 1) == UNSUPPORTED
    assert h.command(INJECT, MOTOR, OK, 0) == ACCEPTED
    assert units.motors_off == 0 and units.motors_wrong == 0
    assert [(e["unit"], e["failure"], e["instance"]) for e in h.events("failure_injected")] == [
        ("motor", "off", 1),
        ("motor", "wrong", 0),
        ("motor", "off", 12),
        ("motor", "ok", 0),
    ]


@pytest.mark.parametrize("unit", [BARO, MAG])
def test_px4_baro_and_mag_off_or_stuck_are_accepted_and_ok_clears(unit):
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    alt0 = -h.ap.pos[2]
    assert h.command(INJECT, unit, OFF) == ACCEPTED
    assert h.command(INJECT, unit, STUCK) == ACCEPTED
    assert h.command(INJECT, unit, WRONG) == UNSUPPORTED  # the simulator has no "wrong" for it
    assert h.ap.failures.units.sensors == {unit: STUCK}
    h.run(6.0)  # more than EKF2_NOAID_TOUT: no position loss from these
    assert h.ap.mode.label == "AUTO.LOITER" and -h.ap.pos[2] == pytest.approx(alt0, abs=0.1)
    assert h.events("position_loss_failsafe") == []
    assert h.command(INJECT, unit, OK) == ACCEPTED
    assert h.ap.failures.units.sensors == {}


@pytest.mark.parametrize(
    "params",
    [
        (77, OFF),  # a unit no one handles
        (mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, OFF),  # rejected by PX4
        (mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL, OK),
        (BATTERY, math.nan),
        (math.nan, OFF),
        (MOTOR, OFF, math.inf),
        (MAG, 1e9),
        (-3, -7, -1),
    ],
)
def test_px4_bad_injections_are_unsupported_and_change_nothing(params):
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    assert h.command(INJECT, *params) == UNSUPPORTED
    h.run(1.0)
    assert h.events("failure_injected") == [] and h.ap.mode.label == "AUTO.LOITER"


# ---------------------------------------------------------------------- ArduPilot
def test_ardupilot_sim_batt_voltage_below_batt_low_volt_warns_after_batt_low_timer():
    h = Harness(scenario(), "ardupilot")
    assert h.ap.params["BATT_LOW_VOLT"] == 10.5 and h.ap.params["BATT_FS_LOW_ACT"] == 0
    h.arm_and_takeoff()
    _param_set(h, "SIM_BATT_VOLTAGE", 10.0)
    t_set = h.ap.t_s
    h.run(1.0)
    assert _battery_mv(h, t_set + 0.5)[0] == 10000
    assert h.run_until(lambda: h.events("battery_failsafe"), 10.5)
    assert h.ap.t_s - t_set == pytest.approx(10.0, abs=0.06)  # BATT_LOW_TIMER
    assert any(t.startswith("Battery 1 is low 10.00V used ") for t in h.ap.statustexts)
    assert "Battery Failsafe" in h.ap.statustexts
    h.run(2.0)
    assert h.ap.mode.label == "GUIDED"  # BATT_FS_LOW_ACT 0: None


def test_ardupilot_battery_failsafe_actions_low_then_critical_and_a_short_dip_is_nothing():
    h = Harness(scenario(), "ardupilot")
    for name, value in (("BATT_FS_LOW_ACT", 2), ("BATT_CRT_VOLT", 10.2), ("BATT_FS_CRT_ACT", 1)):
        _param_set(h, name, value)
    h.arm_and_takeoff()
    _param_set(h, "SIM_BATT_VOLTAGE", 10.4)  # low only
    h.run(5.0)
    _param_set(h, "SIM_BATT_VOLTAGE", 12.6)  # back before BATT_LOW_TIMER: the timer resets
    h.run(8.0)
    assert h.events("battery_failsafe") == []
    _param_set(h, "SIM_BATT_VOLTAGE", 10.4)
    assert h.run_until(lambda: h.ap.mode.label == "RTL", 10.5)
    _param_set(h, "SIM_BATT_VOLTAGE", 10.0)  # critical too
    assert h.run_until(lambda: h.ap.mode.label == "LAND", 10.5)
    assert [e["warning"] for e in h.events("battery_failsafe")] == ["low", "critical"]
    _param_set(h, "SIM_BATT_VOLTAGE", 12.6)
    h.run(2.0)
    assert h.ap.mode.label == "LAND"  # the level never falls back in flight


def test_ardupilot_battery_failsafe_armed_on_the_ground_disarms():
    h = Harness(scenario(), "ardupilot")
    _param_set(h, "BATT_LOW_TIMER", 1)
    _param_set(h, "SIM_BATT_VOLTAGE", 9.0)
    h.run(h.ap.scenario.vehicle.prearm_delay_s + 0.05)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED
    assert h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert h.run_until(lambda: not h.ap.armed, 1.5)
    assert "Battery Failsafe - Disarming" in h.ap.statustexts


def test_ardupilot_sim_rc_fail_no_pulses_fails_safe_after_half_a_second_and_clears():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    _param_set(h, "SIM_RC_FAIL", 1)
    t_set = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "RTL", 1.0)  # FS_THR_ENABLE 1: RTL
    assert h.ap.t_s - t_set == pytest.approx(0.5, abs=0.03)  # FS_RADIO_TIMEOUT_MS
    assert "Radio Failsafe" in h.ap.statustexts
    assert [e["timeout_s"] for e in h.events("radio_failsafe")] == [0.5]
    _param_set(h, "SIM_RC_FAIL", 0)
    h.run(0.1)
    assert "Radio Failsafe Cleared" in h.ap.statustexts and h.events("rc_regained")
    assert h.ap.mode.label == "RTL"


def test_ardupilot_sim_rc_fail_throttle_950_against_fs_thr_value_and_overrides():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    _param_set(h, "SIM_RC_FAIL", 2)
    assert h.run_until(lambda: h.ap.mode.label == "RTL", 0.1)  # 950 us < FS_THR_VALUE 975
    # FS_THR_VALUE at or below 950: the throttle reads valid, no failsafe.
    h = Harness(scenario(), "ardupilot")
    _param_set(h, "FS_THR_VALUE", 950)
    h.arm_and_takeoff()
    _param_set(h, "SIM_RC_FAIL", 2)
    h.run(2.0)
    assert h.ap.mode.label == "GUIDED" and h.events("radio_failsafe") == []
    # RC overrides (MANUAL_CONTROL) keep the input alive whatever the receiver does.
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    _param_set(h, "SIM_RC_FAIL", 1)
    for _ in range(40):
        h.send(h.cli.manual_control_encode(1, 0, 0, 500, 0, 0))
        h.run(0.05)
    assert h.ap.mode.label == "GUIDED" and h.events("radio_failsafe") == []


@pytest.mark.parametrize(
    "name, value", [("SIM_RC_FAIL", 3), ("SIM_RC_FAIL", -1), ("SIM_BATT_VOLTAGE", math.nan)]
)
def test_ardupilot_bad_sim_values_are_refused_and_change_nothing(name, value):
    h = Harness(scenario(), "ardupilot")
    before = h.ap.params[name]
    _param_set(h, name, value)
    h.run(1.0)
    assert h.ap.params[name] == before or (math.isnan(before) and math.isnan(h.ap.params[name]))
    values = [m.param_value for _, m in h.messages("PARAM_VALUE") if m.param_id == name]
    assert values and values[-1] == pytest.approx(before)  # the value in force echoed
    assert h.ap.battery.voltage_override_v is None and h.events("sim_param_set") == []


def test_ardupilot_has_no_failure_injection_command_even_for_other_units():
    h = Harness(scenario(), "ardupilot")
    for unit in (BATTERY, MOTOR, BARO, mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL):
        assert h.command(INJECT, unit, OFF) == UNSUPPORTED
    assert not h.ap.battery.forced_empty


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_battery_failure_over_loopback_udp_reaches_battery_status_and_recovers(flavour, tmp_path):
    """The wire path, a SITL process: PX4's INJECT_FAILURE / ArduPilot's PARAM_SET in, the
    pack's voltage in BATTERY_STATUS out, back on ok / the old voltage; bad input answered."""
    truth = tmp_path / "truth.jsonl"
    c = UdpClient()
    try:
        c.start("--autopilot", flavour, "--speed", "4", "--truth", str(truth), tmp_path=tmp_path)
        c.connect()

        def cell_mv() -> int | None:
            bs = c.last.get("BATTERY_STATUS")
            return None if bs is None else bs.voltages[0]

        c.wait(lambda: cell_mv() is not None, 20, "BATTERY_STATUS")
        normal_mv = cell_mv()
        if flavour == "px4":
            assert c.command(INJECT, BATTERY, OFF) == ACCEPTED
            c.wait(lambda: cell_mv() == 13200, 20, "the empty pack")
            assert c.command(INJECT, BATTERY, math.nan) == UNSUPPORTED
            assert c.command(INJECT, BATTERY, OK) == ACCEPTED
        else:
            c.send(c.packer.mav.param_set_encode(1, 1, b"SIM_BATT_VOLTAGE", 10.0, REAL32))
            c.wait(lambda: cell_mv() == 10000, 20, "SIM_BATT_VOLTAGE")
            c.send(c.packer.mav.param_set_encode(1, 1, b"SIM_RC_FAIL", 5, REAL32))  # refused
            c.wait(lambda: "PARAM_VALUE" in c.last and c.last["PARAM_VALUE"].param_id == "SIM_RC_FAIL", 20)
            assert c.last["PARAM_VALUE"].param_value == 0
            c.send(c.packer.mav.param_set_encode(1, 1, b"SIM_BATT_VOLTAGE", normal_mv / 1000, REAL32))
        c.wait(lambda: abs(cell_mv() - normal_mv) < 50, 20, "the pack back")
        c.proc.send_signal(signal.SIGINT)
        assert c.proc.wait(timeout=20) == 0
        names = [r["event"] for r in read_truth(truth) if r.get("type") == "event"]
        assert ("failure_injected" if flavour == "px4" else "sim_param_set") in names
    finally:
        c.close()


def test_px4_battery_failsafe_already_landing_keeps_landing_without_a_hold():
    h = Harness(scenario(), "px4")
    assert h.ap.params.set("COM_LOW_BAT_ACT", 2)[0]
    h.arm_and_takeoff()
    assert h.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LAND", 0.5)
    assert h.command(INJECT, BATTERY, OFF) == ACCEPTED
    h.run(1.0)
    assert h.ap.mode.label == "AUTO.LAND" and [e["action"] for e in h.events("battery_failsafe")] == [2]
    assert not any("entering Hold" in t for t in h.ap.statustexts)
