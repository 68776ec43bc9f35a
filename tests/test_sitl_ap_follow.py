"""ArduCopter's FOLLOW mode (custom mode 23, AP_Follow): a second system streaming
GLOBAL_POSITION_INT is followed at the FOLL_OFS offset; the mode is refused without
FOLL_ENABLE; a lead silent for 3 s leaves the copter stopped in FOLLOW; foreign and broken
input is dropped as AP_Follow drops it. In process, through pymavlink messages packed with
their sender's system id, in sim time (nothing waits on the wall clock)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

M = mavlink
ACC, FAILED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_FAILED
FOLLOW = 23
LEAD_SYSID = 2


class Lead:
    """Another vehicle on the link: walks at ``vel_ne`` m/s from ``start_ne`` (scenario NED,
    on the ground at home altitude), sending GLOBAL_POSITION_INT at ``rate_hz`` of sim time."""

    def __init__(
        self, h: Harness, start_ne: tuple[float, float], vel_ne: tuple[float, float], sysid: int = 2
    ):
        self.h = h
        self.mav = mavlink.MAVLink(None, sysid, 1)
        self.start_ne, self.vel_ne = start_ne, vel_ne
        self.t0_s = h.ap.t_s

    def ne(self) -> tuple[float, float]:
        dt = self.h.ap.t_s - self.t0_s
        return self.start_ne[0] + self.vel_ne[0] * dt, self.start_ne[1] + self.vel_ne[1] * dt

    def message(self):
        n, e = self.ne()
        return gpi(self.h, self.mav, n, e, 0.0, self.vel_ne)

    def walk(self, seconds: float, rate_hz: float = 5.0) -> None:
        for _ in range(int(round(seconds * rate_hz))):
            self.h.send(self.message())
            self.h.run(1.0 / rate_hz)


def gpi(h: Harness, mav, n: float, e: float, rel_alt_m: float, vel_ne=(0.0, 0.0), hdg_cdeg: int = 65535):
    lat, lon = h.ap.telemetry.latlon(n, e)
    home = h.ap.scenario.home.alt_m
    m = mav.global_position_int_encode(
        h.ap.time_boot_ms, round(lat * 1e7), round(lon * 1e7), round((home + rel_alt_m) * 1000),
        round(rel_alt_m * 1000), round(vel_ne[0] * 100), round(vel_ne[1] * 100), 0, hdg_cdeg,
    )  # fmt: skip
    m.pack(mav)  # the header carries the sender's system id
    return m


def set_param(h: Harness, name: str, value: float, ptype: int = M.MAV_PARAM_TYPE_REAL32) -> None:
    h.send(h.cli.param_set_encode(1, 1, name.encode(), value, ptype))
    assert h.ap.params[name] == pytest.approx(value)


def read_param(h: Harness, name: str):
    k = len(h.rx)
    h.send(h.cli.param_request_read_encode(1, 1, name.encode(), -1))
    (v,) = [m for _, m in h.rx[k:] if m.get_type() == "PARAM_VALUE"]
    return v


def flying(alt_m: float = 5.0) -> Harness:
    h = Harness(flavour="ardupilot")
    h.arm_and_takeoff(alt_m)
    return h


def test_follow_parameters_have_their_4_5_names_types_and_defaults():
    h = Harness(flavour="ardupilot")
    want = {
        "FOLL_ENABLE": (M.MAV_PARAM_TYPE_INT8, 0.0),
        "FOLL_SYSID": (M.MAV_PARAM_TYPE_INT16, 0.0),
        "FOLL_DIST_MAX": (M.MAV_PARAM_TYPE_REAL32, 100.0),
        "FOLL_OFS_TYPE": (M.MAV_PARAM_TYPE_INT8, 0.0),
        "FOLL_OFS_X": (M.MAV_PARAM_TYPE_REAL32, 0.0),
        "FOLL_OFS_Y": (M.MAV_PARAM_TYPE_REAL32, 0.0),
        "FOLL_OFS_Z": (M.MAV_PARAM_TYPE_REAL32, 0.0),
        "FOLL_YAW_BEHAVE": (M.MAV_PARAM_TYPE_INT8, 1.0),
        "FOLL_POS_P": (M.MAV_PARAM_TYPE_REAL32, 0.1),
        "FOLL_ALT_TYPE": (M.MAV_PARAM_TYPE_INT8, 1.0),
    }
    for name, (ptype, value) in want.items():
        v = read_param(h, name)
        assert (v.param_type, v.param_value) == (ptype, pytest.approx(value)), name
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    assert read_param(h, "FOLL_ENABLE").param_value == 1.0
    assert "FOLL_ENABLE" not in Harness(flavour="px4").ap.params


def test_follow_is_refused_without_foll_enable_and_entered_without_a_lead():
    h = flying()
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == FAILED
    assert h.ap.mode.label == "GUIDED"
    assert "Set FOLL_ENABLE = 1" in h.ap.out.statustexts
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    before = list(h.ap.pos)
    # ModeFollow::init asks for FOLL_ENABLE only: no lead heard yet, it flies GUIDED's
    # velocity controller at zero, i.e. holds.
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    h.run(1.1)
    assert h.messages("HEARTBEAT")[-1][1].custom_mode == FOLLOW
    h.run(5.0)
    assert math.dist(before, h.ap.pos) < 0.3
    assert h.ap.mode.label == "FOLLOW"


def test_copter_follows_a_lead_walking_at_1_m_s_at_the_offset_then_stops_when_it_is_lost():
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_X", -6.0)  # 6 m south of the lead
    set_param(h, "FOLL_OFS_Z", -5.0)  # 5 m above it (FOLL_ALT_TYPE 1: above home)
    p = h.ap.pos
    lead = Lead(h, (p[0] + 9.0, p[1] - 3.0), (0.0, 1.0))  # starts 3 m / 3 m off the offset point
    lead.walk(1.0)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    lead.walk(45.0)
    n, e = lead.ne()
    p, v = h.ap.pos, h.ap.vehicle.vel
    assert math.hypot(p[0] - (n - 6.0), p[1] - e) < 0.5  # at the offset after settling
    assert -p[2] == pytest.approx(5.0, abs=0.3)
    assert v[1] == pytest.approx(1.0, abs=0.1) and abs(v[0]) < 0.1  # keeping the lead's pace
    assert int(h.ap.params["FOLL_SYSID"]) == LEAD_SYSID  # the first sender heard, taken
    # Lost: within 3 s it flies on along the lead's projected track, then stops in FOLLOW.
    h.run(2.0)
    assert h.ap.vehicle.vel[1] > 0.8
    h.run(4.0)
    v = h.ap.vehicle.vel
    assert math.hypot(v[0], v[1]) < 0.1 and abs(v[2]) < 0.1
    assert h.ap.mode.label == "FOLLOW"
    stopped = list(h.ap.pos)
    h.run(5.0)
    assert math.dist(stopped, h.ap.pos) < 0.3
    # Heard again (on the same track): it catches up.
    lead.walk(40.0)
    n, e = lead.ne()
    assert math.hypot(h.ap.pos[0] - (n - 6.0), h.ap.pos[1] - e) < 1.0


def test_zero_offsets_are_taken_from_where_the_copter_is_and_cleared_on_leaving():
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_TYPE", 1, M.MAV_PARAM_TYPE_INT8)  # relative, but no heading sent
    p = h.ap.pos
    lead = Lead(h, (p[0] + 4.0, p[1] + 3.0), (0.0, 0.0))
    lead.walk(1.0)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    lead.walk(1.0)
    assert "N-E-D follow offset loaded" in h.ap.out.statustexts
    ofs = [read_param(h, f"FOLL_OFS_{a}").param_value for a in "XYZ"]
    assert ofs == [
        pytest.approx(-4.0, abs=0.05),
        pytest.approx(-3.0, abs=0.05),
        pytest.approx(-5.0, abs=0.05),
    ]
    assert h.ap.params["FOLL_OFS_TYPE"] == 0  # NED offsets set the type to match
    before = list(h.ap.pos)
    lead.walk(5.0)
    assert math.dist(before, h.ap.pos) < 0.2  # already at its offset: stays
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 5) == ACC  # LOITER: ModeFollow::exit
    assert [h.ap.params[f"FOLL_OFS_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0]


def test_relative_offsets_turn_with_the_leads_heading():
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_TYPE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_X", -5.0)  # 5 m behind the lead
    set_param(h, "FOLL_OFS_Z", -5.0)
    p = list(h.ap.pos)
    lead = (p[0] + 2.0, p[1] + 5.0)  # the lead faces east (9000 cdeg): behind it is west
    mav = mavlink.MAVLink(None, LEAD_SYSID, 1)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    for _ in range(200):
        h.send(gpi(h, mav, *lead, 0.0, hdg_cdeg=9000))
        h.run(0.2)
    assert math.hypot(h.ap.pos[0] - lead[0], h.ap.pos[1] - (lead[1] - 5.0)) < 0.3


def test_own_system_id_other_leads_broken_and_far_positions_are_not_followed():
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    fol = h.ap.ap_follow
    assert fol is not None
    p = h.ap.pos
    own = mavlink.MAVLink(None, 1, 2)  # our own system id (another component)
    for _ in range(5):
        h.send(gpi(h, own, p[0] + 5.0, p[1], 0.0))
        h.run(0.2)
    assert not fol.have_target() and h.ap.params["FOLL_SYSID"] == 0
    assert h.ap.out.counters["follow_not_from_lead"] == 5
    # FOLL_SYSID chosen: another system is not the lead.
    set_param(h, "FOLL_SYSID", 3, M.MAV_PARAM_TYPE_INT16)
    h.send(gpi(h, mavlink.MAVLink(None, LEAD_SYSID, 1), p[0] + 5.0, p[1], 0.0))
    assert not fol.have_target()
    set_param(h, "FOLL_SYSID", 0, M.MAV_PARAM_TYPE_INT16)
    lead = mavlink.MAVLink(None, LEAD_SYSID, 1)
    zero = lead.global_position_int_encode(h.ap.time_boot_ms, 0, 0, 0, 0, 0, 0, 0, 65535)
    zero.pack(lead)
    h.send(zero)
    assert not fol.have_target()  # "ignore message if lat and lon are (exactly) zero"
    # FOLLOW_TARGET with non-finite altitude or velocity: dropped, nothing raised.
    lat, lon = h.ap.telemetry.latlon(p[0] + 5.0, p[1])
    home = h.ap.scenario.home.alt_m
    for alt, vel in ((math.nan, 0.0), (home, math.inf), (home, math.nan)):
        m = lead.follow_target_encode(
            h.ap.t_us // 1000, 3, round(lat * 1e7), round(lon * 1e7), alt,
            [vel, 0.0, 0.0], [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0,
        )  # fmt: skip
        m.pack(lead)
        h.send(m)
    assert not fol.have_target()
    assert h.ap.out.counters["follow_non_finite"] == 3
    # Beyond FOLL_DIST_MAX (100 m): heard, but not followed: the copter holds.
    before = list(h.ap.pos)
    for _ in range(25):
        h.send(gpi(h, lead, p[0] + 150.0, p[1], 0.0))
        h.run(0.2)
    assert fol.have_target() and fol.dist_and_vel() is None
    assert math.dist(before, h.ap.pos) < 0.3
    assert h.ap.out.counters.get("handler_errors", 0) == 0
    assert h.ap.mode.label == "FOLLOW"


def test_a_follow_target_message_is_a_lead_too_and_the_automatic_lead_is_forgotten():
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_X", -3.0)
    set_param(h, "FOLL_OFS_Z", -5.0)
    p = list(h.ap.pos)
    lead = mavlink.MAVLink(None, 7, 1)
    lat, lon = h.ap.telemetry.latlon(p[0] + 6.0, p[1])
    home = h.ap.scenario.home.alt_m
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    for _ in range(150):
        m = lead.follow_target_encode(
            h.ap.t_us // 1000, 1, round(lat * 1e7), round(lon * 1e7), home,
            [0.0] * 3, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0,
        )  # fmt: skip
        m.pack(lead)
        h.send(m)
        h.run(0.2)
    assert math.hypot(h.ap.pos[0] - (p[0] + 3.0), h.ap.pos[1] - p[1]) < 0.3
    assert read_param(h, "FOLL_SYSID").param_value == 7.0
    h.run(10.5)  # 10 s without the lead: the automatic choice is forgotten at the next message
    assert read_param(h, "FOLL_SYSID").param_value == 0.0


def test_follow_over_udp_in_lockstep_with_a_second_system_on_the_link(tmp_path):
    """The SITL process in --lockstep: the pilot (system 255) enables FOLL_ENABLE and asks for
    FOLLOW; a lead (system 2, same socket) sends GLOBAL_POSITION_INT walking east at 1 m/s,
    stamped in vehicle time; the copter settles at FOLL_OFS from it."""
    from sitl_util import UdpClient

    from sim.sitl.link import Packer

    class TimesyncClient(UdpClient):
        """Echoes vehicle time with TIMESYNC rather than setpoints: a setpoint would end
        GUIDED's take-off (and FOLLOW ignores them)."""

        def setpoint(self, vn: float, ve: float, vd: float):
            return self.packer.mav.timesync_encode(1, self.vehicle_ms * 1_000_000)

    c = TimesyncClient()
    lead = Packer(LEAD_SYSID, 1, None)
    try:
        c.start("--lockstep", "--lockstep-idle-s", "60", "--autopilot", "ardupilot", tmp_path=tmp_path)
        c.stream = (0.0, 0.0, 0.0)  # 20 Hz echoes: the SITL runs as fast as the client
        c.connect()
        c.wait(lambda: "GLOBAL_POSITION_INT" in c.last, 20, "a position")
        gp0 = c.last["GLOBAL_POSITION_INT"]
        lat0, lon0, r = gp0.lat * 1e-7, gp0.lon * 1e-7, 6378137.0
        for name, value, ptype in (
            ("FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8),
            ("FOLL_OFS_X", -4.0, M.MAV_PARAM_TYPE_REAL32),
            ("FOLL_OFS_Z", -5.0, M.MAV_PARAM_TYPE_REAL32),
        ):
            c.send(c.packer.mav.param_set_encode(1, 1, name.encode(), value, ptype))
            c.wait(
                lambda n=name: any(m.get_type() == "PARAM_VALUE" and m.param_id == n for _, m in c.log),
                10,
                name,
            )
        c.wait(lambda: c.vehicle_ms > 2000, 30, "pre-arm")
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACC
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACC
        assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == ACC
        c.wait(lambda: c.position() is not None and -c.position().z > 4.9, 60, "take-off")
        t0_ms = c.vehicle_ms
        sent = {"next": t0_ms}

        def lead_ne(t_ms: int) -> tuple[float, float]:
            return 4.0, (t_ms - t0_ms) * 1e-3  # 4 m north of the start, walking east

        def send_lead(t_ms: int) -> None:  # 5 Hz of vehicle time, riding on the echo stream
            if t_ms < sent["next"]:
                return
            sent["next"] = t_ms + 200
            n, e = lead_ne(t_ms)
            lat = lat0 + math.degrees(n / r)
            lon = lon0 + math.degrees(e / (r * math.cos(math.radians(lat0))))
            m = lead.mav.global_position_int_encode(
                t_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round(gp0.alt - gp0.relative_alt),
                0,
                0,
                100,
                0,
                65535,
            )
            c.sock.sendto(lead.pack(m), c.peer)

        c.on_setpoint = send_lead
        c.wait(lambda: c.vehicle_ms > t0_ms + 1000, 30, "the lead heard")
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
        c.wait(lambda: c.vehicle_ms > t0_ms + 45_000, 120, "45 s of following")
        pos = c.position()
        n, e = lead_ne(pos.time_boot_ms)
        assert math.hypot(pos.x - (n - 4.0), pos.y - e) < 0.5
        assert -pos.z == pytest.approx(5.0, abs=0.3)
        assert pos.vy == pytest.approx(1.0, abs=0.1)
        assert c.heartbeat_mode() == FOLLOW
    finally:
        c.close()


@pytest.mark.parametrize("behave", [0, 1, 2, 3])
def test_foll_yaw_behave_turns_the_copter(behave):
    """0 keeps the heading, 1 faces the lead, 2 takes the lead's heading (GLOBAL_POSITION_INT
    hdg 135 deg), 3 faces the direction of flight (the lead walks north-east at 1.5 m/s); the
    copter starts facing north, so each has its own answer."""
    h = flying(5.0)
    set_param(h, "FOLL_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_YAW_BEHAVE", behave, M.MAV_PARAM_TYPE_INT8)
    set_param(h, "FOLL_OFS_Y", -8.0)  # 8 m west of the lead: facing it is facing east
    set_param(h, "FOLL_OFS_Z", -5.0)
    yaw0 = h.ap.yaw_rad
    p = list(h.ap.pos)
    mav = mavlink.MAVLink(None, LEAD_SYSID, 1)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, FOLLOW) == ACC
    t0 = h.ap.t_s
    v = 1.5 / math.sqrt(2.0)
    for _ in range(150):
        walked = v * (h.ap.t_s - t0)
        h.send(gpi(h, mav, p[0] + walked, p[1] + 8.0 + walked, 0.0, (v, v), hdg_cdeg=13500))
        h.run(0.2)
    assert abs(yaw0) < 0.01
    want = {0: 0.0, 1: math.radians(90.0), 2: math.radians(135.0), 3: math.radians(45.0)}[behave]
    err = (h.ap.yaw_rad - want + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(err)) < 3.0
