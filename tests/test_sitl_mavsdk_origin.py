"""MAVSDK 4.x's Telemetry.get_gps_global_origin against the SITL (it asks for GPS_GLOBAL_ORIGIN
with REQUEST_MESSAGE): the origin is the vehicle's start, as PX4's EKF2 and ArduPilot's EKF3
set it at the first fix."""

from __future__ import annotations

import math

import pytest
from mavsdk.plugins.telemetry import Telemetry
from mavsdk_util import healthy, mavsdk_sitl

R_M = 6378137.0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_reads_the_gps_global_origin(tmp_path, autopilot):
    with mavsdk_sitl(tmp_path, "--speed", "2", "--autopilot", autopilot) as system:
        tel = Telemetry(system)
        (pos,) = healthy(tel, "position")
        p = pos.wait(lambda v: v.latitude_deg == v.latitude_deg, 20, "a position")
        o = tel.get_gps_global_origin()
    # The vehicle stands on its start: the origin is where it is (flat earth, 1e-7 deg).
    assert o.latitude_deg == pytest.approx(p.latitude_deg, abs=2e-7)
    assert o.longitude_deg == pytest.approx(p.longitude_deg, abs=2e-7)
    assert o.altitude_m == pytest.approx(p.absolute_altitude_m, abs=0.05)
    assert math.isfinite(o.altitude_m)
