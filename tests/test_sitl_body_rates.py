"""SET_ATTITUDE_TARGET with body rates: PX4's rate setpoint in OFFBOARD (ATTITUDE_IGNORE with
roll and pitch rates), ArduCopter's rate control and its attitude advanced by the rates in
GUIDED; flown as an attitude turning at the rates, which each vehicle model follows with its
attitude lag (sim/sitl/CONTRACT.md "Attitude targets"). In process, pymavlink."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
ATT_IGNORE = 128
THROTTLE_IGNORE = 64
YAW_RATE_IGNORE = 4
RATES_IGNORED = 0b111
LEVEL_Q = [1.0, 0.0, 0.0, 0.0]


def _model(name: str):
    sc = scenario()
    return dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, model=name))


def _rates_msg(h: Harness, p: float, q: float, r: float, thrust: float, mask: int = ATT_IGNORE, quat=None):
    return h.cli.set_attitude_target_encode(h.ap.time_boot_ms, 1, 1, mask, quat or LEVEL_Q, p, q, r, thrust)


def _fly(h: Harness, seconds: float, *args, **kw) -> None:
    t_end = h.ap.t_s + seconds
    while h.ap.t_s < t_end - 1e-9:
        h.send(_rates_msg(h, *args, **kw))
        h.run(0.05)


def _forward_m_s(h: Harness) -> float:
    y = h.ap.yaw_rad
    return h.ap.vel[0] * math.cos(y) + h.ap.vel[1] * math.sin(y)


def _right_m_s(h: Harness) -> float:
    y = h.ap.yaw_rad
    return -h.ap.vel[0] * math.sin(y) + h.ap.vel[1] * math.cos(y)


def _px4_rates_offboard(h: Harness, hover: float) -> None:
    h.arm_and_takeoff()
    _fly(h, 0.5, 0.0, 0.0, 0.0, hover)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == ACCEPTED  # the rate stream is the signal
    assert h.ap.mode.label == "OFFBOARD"
    _fly(h, 1.0, 0.0, 0.0, 0.0, hover)


@pytest.mark.parametrize("model", ["ideal_lag", "multicopter"])
def test_px4_pitch_rate_tilts_at_the_rate_and_the_tilt_flies_forward(model):
    h = Harness(_model(model), "px4")
    hover = 0.5 if model == "ideal_lag" else 1.0 / h.ap.scenario.vehicle.thrust_to_weight
    _px4_rates_offboard(h, hover)
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.0, abs=1e-9)
    _fly(h, 0.5, 0.0, -0.2, 0.0, hover)  # nose down at 0.2 rad/s for 0.5 s
    at = h.ap.modes.attitude_command()
    assert at.tilt_rad == pytest.approx(0.1, abs=0.011)  # 0.2 rad/s x 0.5 s (one message late at most)
    tilt = at.tilt_rad
    v0 = _forward_m_s(h)
    _fly(h, 1.0, 0.0, 0.0, 0.0, hover / math.cos(tilt))  # zero rates: the tilt is held
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(tilt, abs=1e-9)
    gain = _forward_m_s(h) - v0
    assert gain == pytest.approx(9.81 * math.tan(tilt), rel=0.35)  # ~g tan(tilt) over 1 s
    if model == "ideal_lag":  # the multicopter also drifts with the air, untethered
        assert abs(_right_m_s(h)) < 0.1
    _fly(h, 0.5, 0.0, 0.2, 0.0, hover)  # back up
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.0, abs=0.011)
    assert h.ap.counters["rx_attitude_target_body_rates"] > 0
    assert h.ap.counters.get("handler_errors", 0) == 0


def test_px4_yaw_rate_turns_and_an_ignored_yaw_rate_keeps_the_measured_one():
    h = Harness(_model("multicopter"), "px4")
    hover = 1.0 / h.ap.scenario.vehicle.thrust_to_weight
    _px4_rates_offboard(h, hover)
    y0 = h.ap.yaw_rad
    _fly(h, 2.0, 0.0, 0.0, 0.5, hover)
    turned = (h.ap.yaw_rad - y0 + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(1.0, abs=0.2)  # 0.5 rad/s for 2 s, less the yaw lag
    assert h.ap.vehicle.yaw_rate_rad_s == pytest.approx(0.5, abs=0.05)
    h.send(_rates_msg(h, 0.0, 0.0, 0.0, hover, mask=ATT_IGNORE | YAW_RATE_IGNORE))
    assert h.ap.modes.attitude.rates_rad_s[2] == pytest.approx(h.ap.vehicle.yaw_rate_rad_s)


def test_px4_rates_without_roll_and_pitch_are_ignored_and_no_offboard_signal():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    for _ in range(10):
        h.send(_rates_msg(h, 0.0, 0.0, 0.3, 0.5, mask=ATT_IGNORE | 0b011))
        h.run(0.05)
    assert h.ap.counters["rx_attitude_target_rates"] == 10
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_px4_rate_setpoint_throttle_ignored_is_no_thrust_and_loss_is_hold():
    h = Harness(_model("multicopter"), "px4")
    hover = 1.0 / h.ap.scenario.vehicle.thrust_to_weight
    _px4_rates_offboard(h, hover)
    h.send(_rates_msg(h, 0.0, 0.0, 0.0, hover, mask=ATT_IGNORE | THROTTLE_IGNORE))
    assert h.ap.modes.attitude_command().thrust == 0.0  # fill_thrust not called: thrust_body zero
    d0 = h.ap.pos[2]
    h.run(0.3)
    assert h.ap.pos[2] > d0 + 0.2  # falling
    h.run(1.0)  # no target for COM_OF_LOSS_T
    assert h.ap.mode.label == "AUTO.LOITER" and len(h.events("offboard_loss_failsafe")) == 1


@pytest.mark.parametrize("model", ["ideal_lag", "multicopter"])
def test_ardupilot_rate_control_rolls_and_levels_after_the_timeout(model):
    h = Harness(_model(model), "ardupilot")
    h.arm_and_takeoff()
    _fly(h, 0.5, 0.0, 0.0, 0.0, 0.5)  # ATTITUDE_IGNORE, all rates 0: hold the attitude
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.0, abs=1e-9)
    alt0 = -h.ap.pos[2]
    _fly(h, 0.5, 0.2, 0.0, 0.0, 0.5)  # roll right at 0.2 rad/s
    tilt = h.ap.modes.attitude_command().tilt_rad
    assert tilt == pytest.approx(0.1, abs=0.011)
    v0 = _right_m_s(h)
    _fly(h, 1.0, 0.0, 0.0, 0.0, 0.5)  # thrust 0.5: climb rate 0, altitude held
    assert _right_m_s(h) - v0 == pytest.approx(9.81 * math.tan(tilt), rel=0.35)
    assert -h.ap.pos[2] == pytest.approx(alt0, abs=0.3)
    h.run(3.1)  # GUID_TIMEOUT: level, rates zero
    assert h.ap.modes.attitude_command().tilt_rad == 0.0
    assert len(h.events("guided_timeout")) == 1
    assert h.ap.counters.get("handler_errors", 0) == 0


def test_ardupilot_attitude_with_rates_advances_the_attitude():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    yaw = h.ap.yaw_rad
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    h.send(_rates_msg(h, 0.0, 0.0, 0.4, 0.5, mask=0, quat=q))
    h.run(1.0)  # input_quaternion turns the desired attitude by the rates until the next one
    at = h.ap.modes.attitude_command()
    assert (at.yaw_rad - yaw + math.pi) % (2 * math.pi) - math.pi == pytest.approx(0.4, abs=0.02)
    h.send(_rates_msg(h, 0.0, 0.0, 0.0, 0.5, mask=RATES_IGNORED, quat=q))  # back to q, no rates
    assert h.ap.modes.attitude_command().yaw_rad == pytest.approx(yaw, abs=1e-6)


def test_ardupilot_some_rates_with_attitude_ignore_is_a_stop():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    h.send(_rates_msg(h, 0.1, 0.0, 0.0, 0.5, mask=ATT_IGNORE | YAW_RATE_IGNORE))
    assert h.ap.modes.attitude is None and h.ap.setpoint.pos == pytest.approx(tuple(h.ap.pos))
    assert h.ap.counters["rx_attitude_target_stop"] == 1


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_non_finite_rates_are_dropped(flavour):
    h = Harness(scenario(), flavour)
    h.arm_and_takeoff()
    before = h.ap.modes.attitude
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)):
        h.send(_rates_msg(h, *bad, 0.5))
    assert h.ap.counters["rx_attitude_target_nonfinite"] == 3
    assert h.ap.modes.attitude is before
    assert h.ap.counters.get("handler_errors", 0) == 0


def test_ardupilot_rates_after_the_timeout_turn_from_level():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    _fly(h, 0.5, 0.2, 0.0, 0.0, 0.5)
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.1, abs=0.011)
    h.run(3.2)  # GUID_TIMEOUT: the controller's target is level now
    h.send(_rates_msg(h, 0.0, 0.0, 0.0, 0.5))
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.0, abs=1e-9)
    assert len(h.events("guided_timeout")) == 1
