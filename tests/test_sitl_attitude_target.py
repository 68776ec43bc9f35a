"""SET_ATTITUDE_TARGET in OFFBOARD (PX4) and GUIDED (ArduPilot): the commanded tilt becomes
horizontal acceleration on both vehicle models, the offboard-loss rules apply to it as to
velocity setpoints (sim/sitl/CONTRACT.md "Attitude targets"). In process, pymavlink."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

from sim.sitl.kinematics import GRAVITY_M_S2

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
RATES_IGNORED = 0b111


def _q(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    """Body-to-NED quaternion (w, x, y, z) of Euler angles (rad), ZYX."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def _att(h: Harness, q, thrust: float, mask: int = RATES_IGNORED):
    return h.cli.set_attitude_target_encode(h.ap.time_boot_ms, 1, 1, mask, q, 0.0, 0.0, 0.0, thrust)


def _fly(h: Harness, seconds: float, q, thrust: float, mask: int = RATES_IGNORED) -> None:
    t_end = h.ap.t_s + seconds
    while h.ap.t_s < t_end - 1e-9:
        h.send(_att(h, q, thrust, mask))
        h.run(0.05)


def _mc(flavour_sc=None):
    sc = flavour_sc or scenario()
    return dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, model="multicopter"))


def test_px4_offboard_attitude_tilt_accelerates_at_g_tan_tilt_and_holds_altitude_at_hover_thrust():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    yaw = h.ap.yaw_rad
    _fly(h, 0.5, _q(yaw=yaw), 0.5)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == ACCEPTED  # the attitude stream is the signal
    _fly(h, 1.0, _q(yaw=yaw), 0.5)
    d0 = h.ap.pos[2]
    tilt = math.radians(8.0)
    hover = 0.5 / math.cos(tilt)  # MPC_THR_HOVER 0.5, tilted: the vertical part holds the weight
    v0 = list(h.ap.vel)
    _fly(h, 0.5, _q(pitch=-tilt, yaw=yaw), hover)  # nose down: forward
    dv = [(h.ap.vel[i] - v0[i]) / 0.5 for i in range(2)]
    ahead = dv[0] * math.cos(yaw) + dv[1] * math.sin(yaw)
    assert ahead == pytest.approx(GRAVITY_M_S2 * math.tan(tilt), rel=0.02)
    assert abs(h.ap.pos[2] - d0) < 0.02
    assert h.ap.counters.get("rx_attitude_target_ok", 0) > 30


def test_px4_attitude_target_loss_is_the_offboard_loss():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    _fly(h, 0.5, _q(yaw=h.ap.yaw_rad), 0.5)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == ACCEPTED
    _fly(h, 1.0, _q(yaw=h.ap.yaw_rad), 0.5)
    t_last = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LOITER", 3.0)
    assert h.ap.t_s - t_last == pytest.approx(h.ap.params["COM_OF_LOSS_T"], abs=0.06)
    assert len(h.events("offboard_loss_failsafe")) == 1


def test_px4_multicopter_follows_the_commanded_tilt():
    h = Harness(_mc(), "px4")
    h.arm_and_takeoff()
    yaw = h.ap.yaw_rad
    _fly(h, 0.5, _q(yaw=yaw), 0.5)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == ACCEPTED
    tilt = math.radians(10.0)
    v0 = list(h.ap.vel)
    _fly(h, 2.0, _q(roll=tilt, yaw=yaw), 0.5 / math.cos(tilt))  # roll right: to the right
    assert h.ap.vehicle.tilt_rad == pytest.approx(tilt, abs=0.01)
    right = (h.ap.vel[1] - v0[1]) * math.cos(yaw) - (h.ap.vel[0] - v0[0]) * math.sin(yaw)
    # 2 s of g tan(10 deg) = 3.5 m/s, less the tilt's lag and the drag
    assert 2.0 < right < 3.5
    _fly(h, 1.0, _q(yaw=yaw), 0.5)
    h.stream = (0.0, 0.0, 0.0)  # back to velocity setpoints: the controller stops it
    h.run(8.0)
    assert math.hypot(h.ap.vel[0], h.ap.vel[1]) < 0.2  # within the turbulence's push
    assert h.ap.mode.label == "OFFBOARD"


@pytest.mark.parametrize("model", ["ideal_lag", "multicopter"])
def test_ardupilot_guided_attitude_thrust_is_a_climb_rate_and_tilt_accelerates(model):
    sc = scenario() if model == "ideal_lag" else _mc()
    h = Harness(sc, "ardupilot")
    h.arm_and_takeoff()  # GUIDED
    yaw = h.ap.yaw_rad
    _fly(h, 2.0, _q(yaw=yaw), 0.5)  # 0.5: hold altitude
    d0 = h.ap.pos[2]
    _fly(h, 3.0, _q(yaw=yaw), 1.0)  # full: climb at WPNAV_SPEED_UP
    assert -h.ap.vel[2] == pytest.approx(h.ap.params["WPNAV_SPEED_UP"] / 100.0, abs=0.1)
    _fly(h, 3.0, _q(yaw=yaw), 0.5)
    d1 = h.ap.pos[2]
    assert d1 < d0 - 3.0
    tilt = math.radians(8.0)
    v0 = list(h.ap.vel)
    _fly(h, 1.0, _q(pitch=-tilt, yaw=yaw), 0.5)
    ahead = (h.ap.vel[0] - v0[0]) * math.cos(yaw) + (h.ap.vel[1] - v0[1]) * math.sin(yaw)
    if model == "ideal_lag":
        assert ahead == pytest.approx(GRAVITY_M_S2 * math.tan(tilt), rel=0.02)
    else:
        assert 0.5 * GRAVITY_M_S2 * math.tan(tilt) < ahead < GRAVITY_M_S2 * math.tan(tilt)
    assert abs(h.ap.pos[2] - d1) < 0.1  # the vertical controller holds the altitude


def test_ardupilot_attitude_timeout_levels_and_refusals_stop():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    yaw = h.ap.yaw_rad
    _fly(h, 1.0, _q(pitch=-0.1, yaw=yaw), 0.5)
    assert h.ap.modes.attitude_command().tilt_rad == pytest.approx(0.1, abs=1e-6)
    h.run(3.1)  # GUID_TIMEOUT 3 s
    assert h.ap.modes.attitude_command().tilt_rad == 0.0
    assert len(h.events("guided_timeout")) == 1
    assert h.ap.mode.label == "GUIDED"
    # Ill-defined inputs: mode_guided.init(true), a stop where the vehicle is.
    for q, mask in (([0.9, 0.0, 0.0, 0.0], RATES_IGNORED), (_q(yaw=yaw), RATES_IGNORED | 64), (_q(), 0b011)):
        _fly(h, 0.2, _q(pitch=-0.1, yaw=yaw), 0.5)
        h.send(_att(h, q, 0.5, mask))
        assert h.ap.modes.attitude is None and h.ap.setpoint.pos == pytest.approx(tuple(h.ap.pos))
    assert h.ap.counters["rx_attitude_target_stop"] == 3


def test_attitude_targets_outside_guided_are_ignored_and_the_capability_is_announced():
    h = Harness(scenario(), "ardupilot")
    h.run(2.0)  # STABILIZE
    h.send(_att(h, _q(), 0.5))
    assert h.ap.counters["rx_attitude_not_guided"] == 1
    for flavour in ("px4", "ardupilot"):
        h = Harness(scenario(), flavour)
        caps = h.ap.telemetry.autopilot_version().capabilities
        assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
