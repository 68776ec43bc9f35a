"""SET_GPS_GLOBAL_ORIGIN and GPS_GLOBAL_ORIGIN: PX4 moves its local origin (the vehicle stays
where it is, the local position jumps, latitude/longitude do not); ArduPilot takes one only
before its first GPS fix and ignores it afterwards. pymavlink, in process, exact sim time."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness
from sitl_util import scenario as sitl_scenario

R_M = 6378137.0
POS_ONLY = 0b110111111000


def _origin_msg(h: Harness, lat_e7: int, lon_e7: int, alt_mm: int, target: int = 1):
    return h.cli.set_gps_global_origin_encode(target, lat_e7, lon_e7, alt_mm, 0)


def _origins(h: Harness, since: int) -> list:
    return [m for _, m in h.rx[since:] if m.get_type() == "GPS_GLOBAL_ORIGIN"]


def _latest(h: Harness, mtype: str):
    return h.messages(mtype)[-1][1]


def _offset_e7(h: Harness, lat_e7: int, lon_e7: int, north_m: float, east_m: float) -> tuple[int, int]:
    lat0 = h.ap.scenario.home.lat_deg
    dlat = math.degrees(north_m / R_M)
    dlon = math.degrees(east_m / (R_M * math.cos(math.radians(lat0))))
    return lat_e7 + round(dlat * 1e7), lon_e7 + round(dlon * 1e7)


def _assert_consistent(h: Harness, origin) -> None:
    """GLOBAL_POSITION_INT = GPS_GLOBAL_ORIGIN + LOCAL_POSITION_NED (flat earth, 1e-7 deg)."""
    h.run(0.2)
    lp, gp = _latest(h, "LOCAL_POSITION_NED"), _latest(h, "GLOBAL_POSITION_INT")
    lat, lon = _offset_e7(h, origin.latitude, origin.longitude, lp.x, lp.y)
    assert abs(lat - gp.lat) <= 2 and abs(lon - gp.lon) <= 2
    assert origin.altitude - lp.z * 1000 == pytest.approx(gp.alt, abs=2)


def _boot_origin(h: Harness):
    n0 = len(h.rx)
    assert h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == 0
    (o,) = _origins(h, n0)
    return o


def test_px4_moves_the_origin_and_the_vehicle_stays_put():
    h = Harness(flavour="px4")
    h.arm_and_takeoff(alt_m=2.0)
    o0 = _boot_origin(h)
    _assert_consistent(h, o0)
    lp0, gp0 = _latest(h, "LOCAL_POSITION_NED"), _latest(h, "GLOBAL_POSITION_INT")
    pos0 = list(h.ap.pos)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 10.0, 5.0)
    n0 = len(h.rx)
    h.send(_origin_msg(h, lat, lon, o0.altitude + 3000))
    (old,) = _origins(h, n0)  # the answer, built before EKF2 ran
    h.run(1.0)  # the 1 Hz stream's next slot: the new origin, once
    old, new = _origins(h, n0)
    assert (old.latitude, old.longitude, old.altitude) == (o0.latitude, o0.longitude, o0.altitude)
    assert (new.latitude, new.longitude, new.altitude) == (lat, lon, o0.altitude + 3000)
    h.run(2.0)
    assert h.ap.pos == pytest.approx(pos0, abs=0.05)  # Hold holds where the vehicle is
    lp, gp = _latest(h, "LOCAL_POSITION_NED"), _latest(h, "GLOBAL_POSITION_INT")
    assert (lp.x, lp.y, lp.z) == pytest.approx((lp0.x - 10.0, lp0.y - 5.0, lp0.z + 3.0), abs=0.06)
    assert (
        abs(gp.lat - gp0.lat) <= 10
        and abs(gp.lon - gp0.lon) <= 10
        and gp.alt == pytest.approx(gp0.alt, abs=60)
    )
    _assert_consistent(h, new)
    assert _boot_origin(h).latitude == lat  # asked again: the new origin
    assert h.events("gps_origin_set")[-1]["alt_m"] == pytest.approx(o0.altitude / 1000 + 3.0)
    assert h.ap.out.counters.get("handler_errors", 0) == 0


def test_px4_local_target_is_flown_in_the_new_frame():
    h = Harness(flavour="px4")
    h.arm_and_takeoff(alt_m=2.0)
    o0 = _boot_origin(h)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, -4.0, 3.0)
    h.send(_origin_msg(h, lat, lon, o0.altitude))
    origin_ned = h.ap.telemetry.origin.ned_m
    start = h.ap.scenario.vehicle_start_ned_m
    assert origin_ned[:2] == pytest.approx((start[0] - 4.0, start[1] + 3.0), abs=0.02)
    h.start_offboard()
    h.stream = None
    for _ in range(300):
        h.send(h.setpoint_msg(0, 0, 0, mask=POS_ONLY, pos=(0.0, 0.0, -4.0)))
        h.run(0.05)
    assert h.ap.pos == pytest.approx([origin_ned[0], origin_ned[1], origin_ned[2] - 4.0], abs=0.06)
    lp = _latest(h, "LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, -4.0), abs=0.06)


@pytest.mark.parametrize(
    "lat_e7, lon_e7, alt_mm, target",
    [
        (900_000_001, 0, 0, 1),  # |lat| > 90
        (0, -1_800_000_001, 0, 1),  # |lon| > 180
        (0, 0, 100_000_000, 1),  # 100 km: beyond "the edge of Space"
        (0, 0, -12_000_000, 1),  # below the Mariana Trench
        (0, 0, 0, 0),  # PX4 takes only its own system id, not broadcast
        (0, 0, 0, 7),
    ],
)
def test_px4_refuses_a_bad_origin_but_answers(lat_e7, lon_e7, alt_mm, target):
    h = Harness(flavour="px4")
    h.run(2.0)
    o0 = _boot_origin(h)
    lp0 = _latest(h, "LOCAL_POSITION_NED")
    n0 = len(h.rx)
    h.send(_origin_msg(h, lat_e7, lon_e7, alt_mm, target=target))
    (answer,) = _origins(h, n0)
    assert (answer.latitude, answer.longitude, answer.altitude) == (o0.latitude, o0.longitude, o0.altitude)
    h.run(0.5)
    lp = _latest(h, "LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == pytest.approx((lp0.x, lp0.y, lp0.z), abs=1e-6)
    assert not h.events("gps_origin_set")
    assert h.ap.out.counters.get("handler_errors", 0) == 0


def test_px4_no_answer_without_a_global_position():
    h = Harness(flavour="px4")
    h.run(2.0)
    h.ap.modes.position_valid = lambda: False  # what the GPS failure leads to
    n0 = len(h.rx)
    h.send(_origin_msg(h, 0, 0, 0))
    assert _origins(h, n0) == []


def test_ardupilot_ignores_the_origin_once_its_own_is_set():
    h = Harness(flavour="ardupilot")
    h.arm_and_takeoff(alt_m=2.0)
    o0 = _boot_origin(h)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 10.0, 5.0)
    alt = o0.altitude + 3000
    lp0 = _latest(h, "LOCAL_POSITION_NED")
    n0 = len(h.rx)
    h.send(_origin_msg(h, lat, lon, alt))
    assert [m for _, m in h.rx[n0:]] == []  # set_ekf_origin returns without a word
    h.run(1.0)
    lp = _latest(h, "LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == pytest.approx((lp0.x, lp0.y, lp0.z), abs=0.05)
    o1 = _boot_origin(h)
    assert (o1.latitude, o1.longitude, o1.altitude) == (o0.latitude, o0.longitude, o0.altitude)
    _assert_consistent(h, o1)
    assert h.ap.out.counters["rx_origin_refused"] == 1


def test_ardupilot_takes_one_origin_before_its_first_fix():
    h = Harness(flavour="ardupilot")
    h.run(0.2)  # booting: no GPS fix, no origin yet
    n0 = len(h.rx)
    assert h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == 0
    assert _origins(h, n0) == []  # send_ekf_origin: no origin, nothing sent
    home = h.ap.scenario.home
    start = h.ap.scenario.vehicle_start_ned_m
    lat0, lon0 = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
    lat, lon = _offset_e7(h, lat0, lon0, start[0] + 2.0, start[1] - 1.0)
    alt_mm = round(home.alt_m * 1000) - 1234  # 1.234 m below the ground: Location keeps cm
    n0 = len(h.rx)
    h.send(_origin_msg(h, lat, lon, alt_mm, target=0))
    (answer,) = _origins(h, n0)
    assert (answer.latitude, answer.longitude, answer.altitude) == (lat, lon, int(alt_mm / 10) * 10)
    n1 = len(h.rx)
    h.send(_origin_msg(h, lat0, lon0, round(home.alt_m * 1000)))  # a second one: refused
    assert _origins(h, n1) == []
    h.run(2.0)  # the fix comes; the origin stays the client's
    lp = _latest(h, "LOCAL_POSITION_NED")
    z_m = -(home.alt_m - answer.altitude / 1000)  # the ground, 1.23 m above the origin
    assert z_m == pytest.approx(-1.23, abs=0.011)
    assert (lp.x, lp.y, lp.z) == pytest.approx((-2.0, 1.0, z_m), abs=0.02)
    _assert_consistent(h, answer)


def test_ardupilot_drops_a_bad_latitude_even_before_its_fix():
    h = Harness(flavour="ardupilot")
    h.run(0.2)
    n0 = len(h.rx)
    h.send(_origin_msg(h, 900_000_001, 0, 0))
    assert _origins(h, n0) == []
    h.run(2.0)
    lp = _latest(h, "LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert not h.events("gps_origin_set")


def test_ardupilot_gps_global_origin_at_an_interval():
    h = Harness(flavour="ardupilot")
    h.run(2.0)
    res = h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 500_000)
    assert res == mavlink.MAV_RESULT_ACCEPTED
    n0 = len(h.rx)
    h.run(2.0)
    assert len(_origins(h, n0)) in (4, 5)  # 2 Hz for 2 s: ArduPilot's streams send every period


@pytest.mark.parametrize("rates", ["sitl", "flavour"])
def test_px4_streams_the_origin_on_a_change_only(rates):
    """GPS_GLOBAL_ORIGIN.hpp at PX4's onboard 1 Hz: one after the fix, then one per move,
    whatever the interval; the answer to a set carries the old origin, the stream the new."""
    h = Harness(sitl_scenario(telemetry_rates=rates), flavour="px4")
    h.run(10.0)
    (first,) = _origins(h, 0)
    assert (
        h.ap.scenario.vehicle.prearm_delay_s <= _t_of(h, first) <= h.ap.scenario.vehicle.prearm_delay_s + 1.0
    )
    res = h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 200_000)
    assert res == mavlink.MAV_RESULT_ACCEPTED
    n0 = len(h.rx)
    h.run(3.0)
    assert _origins(h, n0) == []  # 5 Hz, but nothing changed
    lat, lon = _offset_e7(h, first.latitude, first.longitude, 2.0, -1.0)
    t0 = h.ap.t_s
    h.send(_origin_msg(h, lat, lon, first.altitude))
    h.run(3.0)
    answer, new = _origins(h, n0)
    assert (answer.latitude, answer.longitude) == (first.latitude, first.longitude)
    assert (new.latitude, new.longitude, new.altitude) == (lat, lon, first.altitude)
    assert t0 < _t_of(h, new) <= t0 + 0.2 + 1e-9  # the stream's next slot
    assert new.time_usec == int(round(t0 * 1e6)) and first.time_usec < new.time_usec  # ref_timestamp


def _t_of(h: Harness, msg) -> float:
    return next(t for t, m in h.rx if m is msg)


def _home(h: Harness):
    n0 = len(h.rx)
    assert h.command(mavlink.MAV_CMD_GET_HOME_POSITION) == 0
    (m,) = [m for _, m in h.rx[n0:] if m.get_type() == "HOME_POSITION"]
    return m


def test_px4_home_position_keeps_the_frame_home_was_set_in():
    """In flight PX4 keeps HOME_POSITION's x, y, z from when home was set (HomePosition:
    nothing recomputes them on an origin move); its latitude and longitude never move."""
    h = Harness(flavour="px4")
    h.arm_and_takeoff(alt_m=2.0)
    o0, home0 = _boot_origin(h), _home(h)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 10.0, 5.0)
    h.send(_origin_msg(h, lat, lon, o0.altitude + 3000))
    h.run(2.0)
    home = _home(h)
    assert (home.x, home.y, home.z) == (home0.x, home0.y, home0.z)
    assert (home.latitude, home.longitude, home.altitude) == (home0.latitude, home0.longitude, home0.altitude)
    lp = _latest(h, "LOCAL_POSITION_NED")
    assert lp.x == pytest.approx(home0.x - 10.0, abs=0.1)  # the vehicle's local frame did move
    assert not h.events("home_reset")


def test_px4_home_is_set_again_on_the_ground_after_a_move():
    """Disarmed and landed, commander's hasMovedFromCurrentHomeLocation compares home's old
    x, y, z with the new local position: beyond max(2 eph, 1 m) home is set again where the
    vehicle stands, in the new frame; a move within it changes nothing."""
    h = Harness(flavour="px4")
    h.run(3.0)
    o0, home0 = _boot_origin(h), _home(h)
    assert (home0.x, home0.y, home0.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 1.0, 0.5)  # 1.1 m: within 1.6 m
    h.send(_origin_msg(h, lat, lon, o0.altitude))
    home = _home(h)
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 4.0, -3.0)
    h.send(_origin_msg(h, lat, lon, o0.altitude))
    home = _home(h)
    assert (home.x, home.y, home.z) == pytest.approx((-4.0, 3.0, 0.0), abs=0.01)
    assert (home.latitude, home.longitude) == (home0.latitude, home0.longitude)  # it stood there
    assert len(h.events("home_reset")) == 1
    h.send(_origin_msg(h, lat, lon, o0.altitude - 2000))  # 2 m down: within max(2 epv, 1.5 m)
    assert _home(h).z == pytest.approx(0.0, abs=0.01)
    h.send(_origin_msg(h, lat, lon, o0.altitude - 3000))  # 3 m: beyond it
    assert _home(h).z == pytest.approx(-3.0, abs=0.01)  # the vehicle stands 3 m above it


def test_px4_home_after_landing_disarmed_in_a_moved_frame():
    """An origin move in flight leaves home's x, y, z in the old frame until the vehicle is
    disarmed on the ground: then home is set again where it landed, in the new frame."""
    h = Harness(flavour="px4")
    h.arm_and_takeoff(alt_m=2.0)
    o0 = _boot_origin(h)
    lat, lon = _offset_e7(h, o0.latitude, o0.longitude, 6.0, 0.0)
    h.send(_origin_msg(h, lat, lon, o0.altitude))
    h.command(mavlink.MAV_CMD_NAV_LAND)
    assert h.run_until(lambda: not h.ap.armed, 60.0)
    home = _home(h)
    lp = _latest(h, "LOCAL_POSITION_NED")
    gp = _latest(h, "GLOBAL_POSITION_INT")
    assert (home.x, home.y) == pytest.approx((lp.x, lp.y), abs=0.05)
    assert abs(home.latitude - gp.lat) <= 5 and abs(home.longitude - gp.lon) <= 5  # both moved
    assert home.x == pytest.approx(-6.0, abs=0.3)
    assert len(h.events("home_reset")) == 1


def test_ardupilot_home_position_is_from_its_origin():
    h = Harness(flavour="ardupilot")
    h.arm_and_takeoff(alt_m=2.0)
    home = _home(h)
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_px4_during_boot_no_origin_until_one_is_set():
    h = Harness(flavour="px4")
    h.run(0.2)  # no fix yet: no origin to send
    n0 = len(h.rx)
    h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    assert _origins(h, n0) == []
    home = h.ap.scenario.home
    lat0, lon0 = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
    n1 = len(h.rx)
    h.send(_origin_msg(h, lat0, lon0, round(home.alt_m * 1000)))
    assert _origins(h, n1) == []  # the answer had none to send
    h.run(1.0)
    (new,) = _origins(h, n1)  # the stream sends the new one
    assert (new.latitude, new.longitude) == (lat0, lon0)
    h.run(2.0)
    lp = _latest(h, "LOCAL_POSITION_NED")
    start = h.ap.scenario.vehicle_start_ned_m
    assert (lp.x, lp.y, lp.z) == pytest.approx((start[0], start[1], 0.0), abs=0.02)
