"""Semantics that would give a wrong result without an error if the SITL got them wrong:
each as the flavour's source has it (sim/sitl/CONTRACT.md)."""

from __future__ import annotations

import math

import pytest
from mission_util import InProcess, item, upload
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

POS_YAW = 0b100111111000  # position + yaw


def _face_east(h: Harness) -> None:
    for _ in range(100):
        p = h.ap.pos
        h.send(h.setpoint_msg(0, 0, 0, mask=POS_YAW, pos=(p[0], p[1], p[2]), yaw=math.pi / 2))
        h.run(0.05)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_body_ned_position_is_an_offset_on_ardupilot_and_local_on_px4(flavour):
    h = Harness(flavour=flavour)
    h.arm_and_takeoff()
    h.start_offboard()
    h.stream = None
    _face_east(h)
    n0, e0, d0 = h.ap.pos
    h.send(
        h.setpoint_msg(
            0, 0, 0, mask=POS_YAW, frame=mavlink.MAV_FRAME_BODY_NED, pos=(5.0, 0.0, -1.0), yaw=math.pi / 2
        )
    )
    sp = h.ap.setpoint.pos
    if flavour == "ardupilot":  # 5 m forward (east), 1 m up, from here
        assert sp == pytest.approx((n0, e0 + 5.0, d0 - 1.0), abs=1e-4)
        h.run(15.0)
        assert h.ap.pos == pytest.approx((n0, e0 + 5.0, d0 - 1.0), abs=0.05)
    else:  # local NED as given: relative to the local origin, the start (0, 20, 0)
        o = h.ap.scenario.local_origin_ned_m
        assert sp == pytest.approx((5.0 + o[0], 0.0 + o[1], -1.0), abs=1e-6)
        assert o == (0.0, 20.0, 0.0)


@pytest.mark.parametrize("amsl_m", [5.0, -1000.0])
def test_px4_takeoff_below_the_minimum_is_raised_to_mis_takeoff_alt_not_denied(amsl_m):
    # MAVProxy `takeoff 5` sends 5 m AMSL, far below home: PX4 climbs to MIS_TAKEOFF_ALT.
    h = Harness(flavour="px4")
    h.run(2.0)
    assert h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    k = len(h.rx)
    nan = float("nan")
    res = h.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, amsl_m)
    assert res == mavlink.MAV_RESULT_ACCEPTED
    texts = [m.text for _, m in h.rx[k:] if m.get_type() == "STATUSTEXT"]
    assert f"Using minimum takeoff altitude: {h.ap.params['MIS_TAKEOFF_ALT']:.2f} m" in texts
    h.run(12.0)
    assert -h.ap.pos[2] == pytest.approx(h.ap.params["MIS_TAKEOFF_ALT"], abs=0.1)


def test_ardupilot_land_start_without_a_landing_sequence_fails():
    h = Harness(flavour="ardupilot")
    h.arm_and_takeoff()
    k = len(h.rx)
    assert h.command(mavlink.MAV_CMD_DO_LAND_START) == mavlink.MAV_RESULT_FAILED
    texts = [m.text for _, m in h.rx[k:] if m.get_type() == "STATUSTEXT"]
    assert "Unable to start landing sequence" in texts
    h.run(3.0)
    assert h.ap.mode.label == "GUIDED" and h.ap.in_air
    # PX4 does not take DO_LAND_START from a ground station here.
    assert Harness(flavour="px4").command(mavlink.MAV_CMD_DO_LAND_START) == mavlink.MAV_RESULT_UNSUPPORTED


def test_ardupilot_land_start_jumps_to_the_landing_sequence_in_auto():
    h = Harness(flavour="ardupilot")
    ap, c = h.ap, InProcess(h)
    h.run(0.1)
    n0, e0 = ap.pos[0], ap.pos[1]
    ll = ap.latlon
    items = [
        item(0, mavlink.MAV_CMD_NAV_WAYPOINT, *ll(*ap.home_ned[:2]), 0.0),
        item(1, mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0),
        item(2, mavlink.MAV_CMD_NAV_WAYPOINT, *ll(n0 + 60.0, e0), 5.0),
        item(3, mavlink.MAV_CMD_DO_LAND_START, *ll(n0, e0 + 5.0), 0.0),
        item(4, mavlink.MAV_CMD_NAV_WAYPOINT, *ll(n0, e0 + 10.0), 5.0),
        item(5, mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0),
    ]
    assert upload(c, items).type == mavlink.MAV_MISSION_ACCEPTED
    h.arm_and_takeoff()
    k = len(h.rx)
    assert h.command(mavlink.MAV_CMD_DO_LAND_START) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.mode.label == "AUTO"
    # DO_LAND_START is current, then (a DO item) the next navigation item at once.
    assert [m.seq for _, m in h.rx[k:] if m.get_type() == "MISSION_CURRENT"][:2] == [3, 4]
    assert h.run_until(lambda: ap.on_ground and not ap.armed, 120.0)
    reached = [m.seq for _, m in h.messages("MISSION_ITEM_REACHED")]
    assert 2 not in reached and 4 in reached
    # Landed where item 4 was reached (within WPNAV_RADIUS, 2 m): LAND at lat/lon 0 is "here".
    assert math.dist(ap.pos[:2], (n0, e0 + 10.0)) <= 2.05
