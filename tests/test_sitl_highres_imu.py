"""HIGHRES_IMU on request (PX4's onboard link streams it only when asked): the specific force
of a vehicle at rest is -g on body z, the magnetometer points north through the heading, the
barometer reads the ISA pressure at its altitude; ArduPilot's is not modelled (FAILED)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

from sim.sitl.imu import isa_pressure_pa
from sim.sitl.kinematics import GRAVITY_M_S2

M = mavlink
MID = M.MAVLINK_MSG_ID_HIGHRES_IMU


def test_px4_streams_highres_imu_when_asked_and_it_reads_the_vehicle_at_rest():
    h = Harness(flavour="px4")
    h.ap.vehicle.yaw_rad = 1.0  # facing east-north-east, so body axes are not NED
    h.run(1.0)
    assert h.messages("HIGHRES_IMU") == []  # not streamed by default
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, MID, 20_000) == M.MAV_RESULT_ACCEPTED
    t0 = h.ap.t_s
    h.run(3.0)
    got = h.messages("HIGHRES_IMU", since_s=t0 + 1.0)
    assert len(got) / 2.0 == pytest.approx(50.0, rel=0.05)
    imu = got[-1][1]
    assert (imu.xacc, imu.yacc) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert imu.zacc == pytest.approx(-GRAVITY_M_S2, abs=1e-4)
    yaw = h.ap.vehicle.yaw_rad
    assert yaw == pytest.approx(1.0)
    field_body = math.atan2(imu.ymag, imu.xmag)  # the field's bearing from the nose
    declination = math.atan2(0.008, 0.216)
    assert math.remainder(field_body + yaw, 2 * math.pi) == pytest.approx(declination, abs=1e-3)
    alt_m = h.ap.scenario.home.alt_m - h.ap.vehicle.pos[2]
    assert imu.pressure_alt == pytest.approx(alt_m, abs=1e-3)
    assert imu.abs_pressure == pytest.approx(isa_pressure_pa(alt_m), rel=1e-6)
    assert 90_000 < isa_pressure_pa(500.0) < 96_000  # Pa, as PX4 sends it
    assert imu.fields_updated & (1 << 10) == 0  # no airspeed sensor
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, MID, -1) == M.MAV_RESULT_ACCEPTED


def test_px4_answers_a_request_for_one_and_ardupilot_fails_it():
    px4 = Harness(flavour="px4")
    assert px4.command(M.MAV_CMD_REQUEST_MESSAGE, MID) == M.MAV_RESULT_ACCEPTED
    assert len(px4.messages("HIGHRES_IMU")) == 1
    ap = Harness(flavour="ardupilot")
    assert ap.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, MID, 20_000) == M.MAV_RESULT_FAILED
