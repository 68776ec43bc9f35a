"""The autopilot's local NED: its origin is where the vehicle started (PX4 EKF2 / ArduPilot
EKF3 set it at the first good GPS fix), not the odour source; ``local_origin: source`` keeps
the old frame. The truth stays in the scenario's NED and the plume frame. pymavlink, in
process, exact sim time (no MAVSDK)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

from plume_common.errors import ParameterError
from sim.sitl.scenario import Scenario

POS_ONLY = 0b110111111000  # use position; ignore velocity, acceleration, yaw, yaw rate


def _latest_local(h: Harness):
    return h.messages("LOCAL_POSITION_NED")[-1][1]


def _hold_position_target(h: Harness, pos, seconds: float, frame: int = mavlink.MAV_FRAME_LOCAL_NED) -> None:
    h.stream = None
    for _ in range(int(round(seconds / 0.05))):
        h.send(h.setpoint_msg(0, 0, 0, mask=POS_ONLY, frame=frame, pos=pos))
        h.run(0.05)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_local_position_after_takeoff_is_zero_above_the_start(flavour):
    h = Harness(flavour=flavour)
    start = h.ap.scenario.vehicle_start_ned_m
    assert math.hypot(start[0], start[1]) == pytest.approx(20.0)  # 20 m from the source
    h.run(0.5)
    lp = _latest_local(h)
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)  # on the ground
    h.arm_and_takeoff(alt_m=2.0)
    lp = _latest_local(h)
    assert (lp.x, lp.y) == pytest.approx((0.0, 0.0), abs=0.05) and lp.z == pytest.approx(-2.0, abs=0.15)
    # The truth keeps the scenario's NED and the plume frame: 20 m downwind of the source.
    st = [r for r in h.truth if r["type"] == "state"][-1]
    assert st["ned_m"][:2] == pytest.approx(start[:2], abs=0.05)
    assert st["plume_xy_m"] == pytest.approx(list(h.ap.world.frame.to_plume(*start[:2])), abs=0.05)
    assert st["plume_xy_m"] == pytest.approx([20.0, 0.0], abs=0.05)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_position_target_zero_hovers_above_the_start(flavour):
    # MAVSDK's PositionNedYaw(0, 0, -5) as a PX4/ArduPilot pilot means it: 5 m above where
    # the vehicle took off, not above the odour source 20 m away.
    h = Harness(flavour=flavour)
    h.arm_and_takeoff(alt_m=2.0)
    h.start_offboard()
    h.ap.pos[1] -= 3.0  # displaced 3 m west of the start, as if it had flown off
    _hold_position_target(h, (0.0, 0.0, -5.0), 15.0)
    start = h.ap.scenario.vehicle_start_ned_m
    assert h.ap.pos == pytest.approx([start[0], start[1], -5.0], abs=0.05)
    st = [r for r in h.truth if r["type"] == "state"][-1]
    x0, y0 = h.ap.world.frame.to_plume(start[0], start[1])
    assert st["plume_xy_m"] == pytest.approx([x0, y0], abs=0.06)
    lp = _latest_local(h)
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, -5.0), abs=0.05)


def test_local_offset_target_is_still_an_offset_from_here():
    h = Harness()
    h.arm_and_takeoff(alt_m=2.0)
    h.start_offboard()
    h.stream = None
    n0, e0, d0 = h.ap.pos
    offset = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
    h.send(h.setpoint_msg(0, 0, 0, mask=POS_ONLY, frame=offset, pos=(1.0, -2.0, -1.0)))
    assert h.ap.setpoint.pos == pytest.approx((n0 + 1.0, e0 - 2.0, d0 - 1.0), abs=1e-9)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_local_origin_source_keeps_the_old_frame(flavour):
    h = Harness(scenario(local_origin="source"), flavour=flavour)
    start = h.ap.scenario.vehicle_start_ned_m
    h.arm_and_takeoff(alt_m=2.0)
    lp = _latest_local(h)
    assert (lp.x, lp.y) == pytest.approx((start[0], start[1]), abs=0.05)
    h.start_offboard()
    _hold_position_target(h, (0.0, 5.0, -3.0), 25.0)  # local = scenario NED: 5 m downwind of the source
    assert h.ap.pos == pytest.approx([0.0, 5.0, -3.0], abs=0.05)
    st = [r for r in h.truth if r["type"] == "state"][-1]
    assert st["plume_xy_m"] == pytest.approx([5.0, 0.0], abs=0.06)


def test_global_position_is_the_same_point_in_either_frame():
    # ``home`` (lat/lon) is the scenario's NED origin in both: the geography does not move.
    fixes = []
    for origin in ("home", "source"):
        h = Harness(scenario(local_origin=origin))
        h.run(2.5)
        g = h.messages("GLOBAL_POSITION_INT")[-1][1]
        hp = h.messages("HOME_POSITION")[-1][1]
        fixes.append((g.lat, g.lon, hp.latitude, hp.longitude))
    assert fixes[0] == fixes[1]
    lat, lon = Harness().ap.latlon(0.0, 20.0)  # the start, 20 m east of ``home``
    assert fixes[0][:2] == (round(lat * 1e7), round(lon * 1e7))


def test_local_origin_is_validated_and_defaults_to_home():
    assert Scenario().local_origin == "home"
    sc = Scenario(vehicle_start_ned_m=[3.0, -4.0, 0.0], source_ned_m=[1.0, 2.0])
    assert sc.local_origin_ned_m == (3.0, -4.0, 0.0)
    assert Scenario(local_origin="source", source_ned_m=[1.0, 2.0]).local_origin_ned_m == (1.0, 2.0, 0.0)
    with pytest.raises(ParameterError) as e:
        Scenario(local_origin="gps")
    assert e.value.parameter == "local_origin" and "home, source" in str(e.value)
