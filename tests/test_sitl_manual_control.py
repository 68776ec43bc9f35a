"""MANUAL_CONTROL as RC input (sim/sitl/manual_control.py): the virtual stick in the stick
modes and the RC-loss rules, each flavour as its source has it (sim/sitl/CONTRACT.md
"Manual control and RC loss"). In process, pymavlink messages, exact sim time."""

from __future__ import annotations

import dataclasses
import math
import signal

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, UdpClient, px4_mode, read_truth, scenario

from sim.sitl import VehicleParams

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
CENTRE = (0, 0, 500, 0)  # x forward, y right, z throttle (0..1000), r yaw


def _fly_stick(h: Harness, seconds: float, stick=CENTRE, period_s: float = 0.05) -> None:
    """Stream MANUAL_CONTROL at 20 Hz of sim time for ``seconds``."""
    t_end = h.ap.t_s + seconds
    while h.ap.t_s < t_end - 1e-9:
        x, y, z, r = stick
        h.send(h.cli.manual_control_encode(1, x, y, z, r, 0))
        h.run(period_s)


def _mode(h: Harness, main: int, sub: int = 0) -> int:
    if h.ap.flavour == "px4":
        return h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)
    return h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main)


def _fast_scenario():
    # Fast enough that the stick's speeds, not the vehicle's limits, bind.
    return scenario(vehicle=VehicleParams(takeoff_alt_m=2.0, max_speed_m_s=15.0, max_climb_m_s=3.0))


def test_px4_posctl_needs_the_stick_then_flies_it_at_mpc_vel_manual_and_holds_when_centred():
    h = Harness(_fast_scenario(), "px4")
    h.arm_and_takeoff()
    assert _mode(h, 3) == TEMP_REJECTED  # no manual control yet
    _fly_stick(h, 0.3)
    assert _mode(h, 3) == ACCEPTED
    assert h.ap.mode.label == "POSCTL"
    yaw = h.ap.yaw_rad
    _fly_stick(h, 8.0, (200, 0, 500, 0))  # 20 % forward: 0.2 x MPC_VEL_MANUAL (10 m/s)
    vn, ve, _ = h.ap.vel
    assert math.hypot(vn, ve) == pytest.approx(2.0, abs=0.05)
    assert math.atan2(ve, vn) == pytest.approx(yaw, abs=0.02)  # forward = the heading
    _fly_stick(h, 6.0)  # centred: brake, then hold where it stopped
    p0 = list(h.ap.pos)
    _fly_stick(h, 5.0)
    assert math.dist(p0, h.ap.pos) < 0.05
    d0 = h.ap.pos[2]
    _fly_stick(h, 3.0, (0, 0, 1000, 0))  # full throttle: MPC_Z_VEL_MAX_UP
    assert -h.ap.vel[2] == pytest.approx(h.ap.params["MPC_Z_VEL_MAX_UP"], abs=0.05)
    assert h.ap.pos[2] < d0 - 3.0


def test_px4_rc_loss_in_posctl_holds_for_com_fail_act_t_then_returns():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    _fly_stick(h, 0.3)
    assert _mode(h, 3) == ACCEPTED
    _fly_stick(h, 1.0)
    t_last = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.LOITER", 2.0)
    lost_after = h.ap.t_s - t_last
    assert 0.5 - 0.06 <= lost_after <= 0.5 + 0.06  # COM_RC_LOSS_T
    assert any("entering Hold for 5 seconds" in s for s in h.ap.statustexts)
    t_hold = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "AUTO.RTL", 6.0)  # NAV_RCL_ACT 2
    assert h.ap.t_s - t_hold == pytest.approx(5.0, abs=0.02)  # COM_FAIL_ACT_T
    assert [e["action"] for e in h.events("rc_loss_failsafe")] == [2]


def test_px4_rc_loss_in_offboard_failsafes_unless_com_rcl_except_says_offboard():
    for bits, expect in ((0, "AUTO.LOITER"), (4, "OFFBOARD")):
        h = Harness(scenario(), "px4")
        h.arm_and_takeoff()
        assert h.ap.params.set("COM_RCL_EXCEPT", bits)[0]
        h.stream = (0.0, 0.0, 0.0)
        _fly_stick(h, 0.6)  # setpoints and stick together
        assert _mode(h, 6) == ACCEPTED
        _fly_stick(h, 0.5)
        h.run(2.0)  # setpoints keep coming, the stick does not
        assert h.ap.mode.label == expect, bits
        assert len(h.events("rc_loss_failsafe")) == (0 if bits else 1)


def test_px4_without_any_manual_control_offboard_is_unaffected():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    h.start_offboard()
    h.run(5.0)
    assert h.ap.mode.label == "OFFBOARD"
    assert h.events("rc_loss_failsafe") == []


def test_px4_rc_lost_before_arming_is_not_a_failsafe_once_armed():
    h = Harness(scenario(), "px4")
    _fly_stick(h, 0.5)
    h.run(1.0)  # lost while disarmed
    h.arm_and_takeoff()
    h.run(2.0)
    assert h.ap.mode.label == "AUTO.LOITER"
    assert h.events("rc_loss_failsafe") == []


def test_ardupilot_loiter_flies_the_stick_at_loit_speed_and_alt_hold_climbs_at_pilot_speed_up():
    h = Harness(_fast_scenario(), "ardupilot")
    h.arm_and_takeoff()
    assert _mode(h, 5) == ACCEPTED  # LOITER
    yaw = h.ap.yaw_rad
    _fly_stick(h, 8.0, (0, 200, 500, 0))  # 20 % right: 0.2 x LOIT_SPEED (1250 cm/s)
    vn, ve, _ = h.ap.vel
    assert math.hypot(vn, ve) == pytest.approx(2.5, abs=0.05)
    assert math.atan2(ve, vn) == pytest.approx(yaw + math.pi / 2, abs=0.02)
    _fly_stick(h, 6.0, (0, 0, 550, 0))  # inside THR_DZ (100): hold altitude
    p0 = list(h.ap.pos)
    _fly_stick(h, 4.0, (0, 0, 550, 0))
    assert math.dist(p0, h.ap.pos) < 0.05
    assert _mode(h, 2) == ACCEPTED  # ALT_HOLD
    _fly_stick(h, 3.0, (0, 0, 800, 0))  # (800 - 600) / 400 of PILOT_SPEED_UP (250 cm/s)
    assert -h.ap.vel[2] == pytest.approx(1.25, abs=0.05)
    assert abs(h.ap.vel[0]) < 1e-6 and abs(h.ap.vel[1]) < 1e-6


def test_ardupilot_radio_failsafe_rtl_after_a_second_and_guided_continues_only_with_fs_options():
    h = Harness(scenario(), "ardupilot")
    h.arm_and_takeoff()
    assert _mode(h, 5) == ACCEPTED
    _fly_stick(h, 1.0)
    t_last = h.ap.t_s
    assert h.run_until(lambda: h.ap.mode.label == "RTL", 2.0)
    assert h.ap.t_s - t_last == pytest.approx(1.0, abs=0.06)
    assert "Radio Failsafe" in h.ap.statustexts
    _fly_stick(h, 0.2)
    assert "Radio Failsafe Cleared" in h.ap.statustexts
    assert h.ap.mode.label == "RTL"  # regaining the stick does not change the mode back

    for opts, expect in ((16, "RTL"), (16 | 4, "GUIDED")):
        h = Harness(scenario(), "ardupilot")
        h.arm_and_takeoff()  # ends in GUIDED
        assert h.ap.params.set("FS_OPTIONS", opts)[0]
        _fly_stick(h, 0.5)
        h.run(2.0)
        assert h.ap.mode.label == expect, opts
    assert "Radio Failsafe - Continuing Guided Mode" in h.ap.statustexts


def test_ardupilot_radio_failsafe_on_the_ground_disarms():
    h = Harness(scenario(), "ardupilot")
    h.run(h.ap.scenario.vehicle.prearm_delay_s + 0.05)
    assert _mode(h, 5) == ACCEPTED
    _fly_stick(h, 0.5)
    assert h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    _fly_stick(h, 0.5)
    h.run(1.5)
    assert not h.ap.armed
    assert "Radio Failsafe - Disarming" in h.ap.statustexts


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_bad_manual_control_is_ignored_and_counted(flavour):
    h = Harness(scenario(), flavour)
    h.send(h.cli.manual_control_encode(1, 5000, 0, 500, 0, 0))  # out of range
    h.send(h.cli.manual_control_encode(7, 0, 0, 500, 0, 0))  # another system
    assert h.ap.counters.get("rx_manual_control_ignored") == 2
    assert not h.ap.modes.manual.seen


@pytest.mark.parametrize("flavour, mode, max_tilt_deg", [("px4", 2, 35.0), ("ardupilot", 2, 30.0)])
def test_multicopter_altitude_modes_fly_the_stick_as_tilt_and_level_when_centred(flavour, mode, max_tilt_deg):
    """ALTCTL / ALT_HOLD on the multicopter: stick x MPC_MAN_TILT_MAX / ANGLE_MAX of tilt."""
    sc = _fast_scenario()
    sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, model="multicopter"))
    h = Harness(sc, flavour)
    h.arm_and_takeoff()
    _fly_stick(h, 0.5)
    assert _mode(h, mode) == ACCEPTED
    yaw = h.ap.yaw_rad
    v0 = list(h.ap.vel)
    _fly_stick(h, 2.0, (200, 0, 500, 0))
    assert h.ap.vehicle.tilt_rad == pytest.approx(math.radians(0.2 * max_tilt_deg), abs=0.01)
    ahead = (h.ap.vel[0] - v0[0]) * math.cos(yaw) + (h.ap.vel[1] - v0[1]) * math.sin(yaw)
    assert ahead > 1.0  # accelerating forward, not holding a velocity
    d0 = h.ap.pos[2]
    _fly_stick(h, 3.0)
    assert h.ap.vehicle.tilt_rad < 0.01  # centred: level
    assert abs(h.ap.pos[2] - d0) < 0.2  # the climb rate 0 holds the height


def test_px4_stick_over_udp_flies_posctl_and_its_loss_returns(tmp_path):
    """The wire path: MANUAL_CONTROL from a pymavlink client to the SITL process (speed 1)."""
    truth = tmp_path / "truth.jsonl"
    c = UdpClient()
    try:
        c.start("--speed", "1", "--truth", str(truth), tmp_path=tmp_path)
        c.connect()

        def stick(seconds: float, x: int = 0) -> None:
            t_end = c.vehicle_ms + seconds * 1000
            while c.vehicle_ms < t_end:
                c.send(c.packer.mav.manual_control_encode(1, x, 0, 500, 0, 0))
                c.pump(0.02)

        def ready() -> bool:
            ss = c.last.get("SYS_STATUS")
            return bool(ss and ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)

        c.wait(ready, 20, "pre-arm")
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 2.0) == ACCEPTED
        c.wait(lambda: c.heartbeat_mode() == px4_mode(4, 3) and -c.position().z > 1.8, 30, "hold")
        stick(0.5)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == ACCEPTED
        stick(3.0, x=200)
        p = c.position()
        assert math.hypot(p.vx, p.vy) == pytest.approx(2.0, abs=0.1)
        c.wait(lambda: c.heartbeat_mode() == px4_mode(4, 3), 10, "Hold after RC loss")
        c.wait(lambda: c.heartbeat_mode() == px4_mode(4, 5), 15, "RTL after COM_FAIL_ACT_T")
        c.proc.send_signal(signal.SIGINT)
        assert c.proc.wait(timeout=20) == 0
        (ev,) = [r for r in read_truth(truth) if r.get("event") == "rc_loss_failsafe"]
        assert ev["action"] == 2 and ev["timeout_s"] == 0.5
    finally:
        c.close()
