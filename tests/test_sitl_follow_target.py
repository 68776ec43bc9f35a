"""PX4's follow-target mode: AUTO.FOLLOW_TARGET entered by DO_SET_MODE (AUTO sub mode 8),
FOLLOW_TARGET messages steer it: the vehicle flies FLW_TGT_DST behind the target's direction
of travel (FLW_TGT_FA 180) at FLW_TGT_HT above home, and stops when the target goes silent
for 3 s; ArduPilot's FOLLOW (test_sitl_ap_follow.py) ignores it while FOLL_ENABLE is 0."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

M = mavlink
ACC = M.MAV_RESULT_ACCEPTED


def _target(h: Harness, north_m: float, east_m: float, vel_ne: tuple[float, float], alt_amsl_m: float):
    lat, lon = h.ap.telemetry.latlon(north_m, east_m)
    return h.cli.follow_target_encode(
        h.ap.t_us, 1, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_amsl_m,
        [vel_ne[0], vel_ne[1], 0.0], [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0,
    )  # fmt: skip


def test_px4_follows_a_moving_target_from_behind_at_the_follow_height_and_stops_when_it_is_lost():
    h = Harness(flavour="px4")
    h.arm_and_takeoff(2.0)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8) == ACC
    h.run(1.1)
    hb = h.messages("HEARTBEAT")[-1][1]
    assert hb.custom_mode == (4 << 16) | (8 << 24)
    home_alt_m = h.ap.scenario.home.alt_m
    start_n, start_e = h.ap.pos[0] + 5.0, h.ap.pos[1]
    speed_m_s = 1.0  # the target walks east
    t0 = h.ap.t_s
    for _ in range(60):  # 30 s at 2 Hz, as MAVSDK's follow_me sends it
        east = start_e + speed_m_s * (h.ap.t_s - t0)
        h.send(_target(h, start_n, east, (0.0, speed_m_s), home_alt_m))
        h.run(0.5)
    target_e = start_e + speed_m_s * (h.ap.t_s - t0)
    p = h.ap.pos
    assert -p[2] == pytest.approx(8.0, abs=0.3)  # FLW_TGT_HT above home (FLW_TGT_ALT_M 0)
    assert p[0] == pytest.approx(start_n, abs=0.5)
    assert target_e - p[1] == pytest.approx(8.0, abs=1.0)  # FLW_TGT_DST behind it
    assert h.ap.vehicle.vel[1] == pytest.approx(speed_m_s, abs=0.2)  # keeping pace
    h.run(5.0)  # silent for more than 3 s: lost, it stops where it is
    v = h.ap.vehicle.vel
    assert math.hypot(v[0], v[1]) < 0.1
    assert h.ap.mode.label == "AUTO.FOLLOW_TARGET"


def test_px4_without_a_target_holds_and_ardupilot_ignores_follow_target_while_not_enabled():
    h = Harness(flavour="px4")
    h.arm_and_takeoff(2.0)
    before = list(h.ap.pos)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8) == ACC
    h.run(5.0)
    assert math.dist(before, h.ap.pos) < 0.3
    ap = Harness(flavour="ardupilot")
    ap.send(_target(ap, 0.0, 0.0, (0.0, 0.0), ap.ap.scenario.home.alt_m))
    assert ap.ap.out.counters.get("rx_ignored", 0) >= 1
    assert ap.ap.ap_follow is not None and not ap.ap.ap_follow.have_target()
