"""MAV_CMD_INJECT_FAILURE (sim/sitl/failure_injection.py): SYS_FAILURE_EN, GPS off/on and
the position loss that follows (sim/sitl/CONTRACT.md "Failure injection"). In process,
pymavlink."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

INJECT = mavlink.MAV_CMD_INJECT_FAILURE
GPS, OFF, OK = mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_OK
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


def _last(h: Harness, mtype: str) -> float | None:
    got = h.messages(mtype)
    return got[-1][0] if got else None


def test_px4_refuses_injection_unless_sys_failure_en():
    h = Harness(scenario(), "px4")
    assert h.ap.params["SYS_FAILURE_EN"] == 1  # PX4's SITL rcS sets it
    assert h.ap.params.set("SYS_FAILURE_EN", 0)[0]
    assert h.command(INJECT, GPS, OFF) == mavlink.MAV_RESULT_DENIED
    assert h.ap.failures.gps_off_since_us is None


def test_px4_gps_off_in_offboard_loses_the_position_after_noaid_tout_and_descends_blind():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    h.start_offboard()
    t_off = h.ap.t_s
    assert h.command(INJECT, GPS, OFF) == ACCEPTED
    h.run(4.0)
    assert _last(h, "GPS_RAW_INT") <= t_off + 0.01  # no GPS data from the moment it is off
    assert _last(h, "LOCAL_POSITION_NED") > t_off + 3.9  # the estimator dead-reckons
    assert h.ap.mode.label == "OFFBOARD"
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LAND", 1.5)
    assert h.ap.t_s - t_off == pytest.approx(5.0, abs=0.02)  # EKF2_NOAID_TOUT 5 s
    assert "Failsafe activated" in h.ap.statustexts
    t_loss = h.ap.t_s
    h.run(1.0)
    assert h.ap.vel[2] == pytest.approx(h.ap.params["MPC_LAND_SPEED"], abs=0.05)  # descending
    assert abs(h.ap.vel[0]) < 0.05 and abs(h.ap.vel[1]) < 0.05
    assert _last(h, "LOCAL_POSITION_NED") <= t_loss
    assert _last(h, "GLOBAL_POSITION_INT") <= t_loss
    # No position: the modes that need one are refused.
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    h.send(h.cli.manual_control_encode(1, 0, 0, 500, 0, 0))  # a stick: POSCTL still needs a position
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert h.run_until(lambda: not h.ap.armed, 15.0)  # lands and disarms
    assert [e["mode"] for e in h.events("position_loss_failsafe")] == ["OFFBOARD"]
    assert h.command(INJECT, GPS, OK) == ACCEPTED
    t_ok = h.ap.t_s
    h.run(1.0)
    assert _last(h, "LOCAL_POSITION_NED") > t_ok and _last(h, "GPS_RAW_INT") > t_ok


def test_px4_gps_off_on_the_ground_is_no_failsafe_and_gps_back_in_time_keeps_flying():
    h = Harness(scenario(), "px4")
    h.run(2.0)
    assert h.command(INJECT, GPS, OFF) == ACCEPTED
    h.run(6.0)
    assert h.events("position_loss_failsafe") == [] and h.ap.mode.label == "AUTO.LOITER"
    assert h.command(INJECT, GPS, OK) == ACCEPTED
    h.arm_and_takeoff()
    assert h.command(INJECT, GPS, OFF) == ACCEPTED
    h.run(3.0)
    assert h.command(INJECT, GPS, OK) == ACCEPTED  # back within EKF2_NOAID_TOUT
    h.run(5.0)
    assert h.ap.mode.label == "AUTO.LOITER" and h.events("position_loss_failsafe") == []


@pytest.mark.parametrize(
    "unit, ftype",
    [
        (GPS, mavlink.FAILURE_TYPE_STUCK),  # the simulator knows the unit, not the type
        (mavlink.FAILURE_UNIT_SENSOR_GYRO, OFF),  # handled by PX4 SITL, not modelled here
        (mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL, OFF),  # no PX4 module acts on it
    ],
)
def test_px4_failures_not_modelled_are_unsupported(unit, ftype):
    h = Harness(scenario(), "px4")
    assert h.command(INJECT, unit, ftype) == mavlink.MAV_RESULT_UNSUPPORTED


def test_ardupilot_has_no_failure_injection_command():
    h = Harness(scenario(), "ardupilot")
    assert h.command(INJECT, GPS, OFF) == mavlink.MAV_RESULT_UNSUPPORTED
