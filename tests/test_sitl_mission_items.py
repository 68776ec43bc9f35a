"""The DO_ and CONDITION_ items of a survey plan flown in PX4 AUTO.MISSION / ArduPilot AUTO,
in process, through pymavlink messages and in sim time (lockstep: nothing waits on the wall
clock): the speed along the leg after DO_CHANGE_SPEED, DO_JUMP's repeats in the
MISSION_ITEM_REACHED order, the delays' durations in vehicle time, RTL to the home
DO_SET_HOME set, CONDITION_YAW, and the items a flavour refuses at upload or in its
feasibility check."""

from __future__ import annotations

import math

import pytest
from mission_util import InProcess, item, upload
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

M = mavlink
MISSION_FRAME = M.MAV_FRAME_MISSION


def _do(seq: int, cmd: int, **kw):
    """A command item without a position (MAV_FRAME_MISSION, as QGroundControl sends them)."""
    return item(seq, cmd, 0.0, 0.0, 0.0, frame=kw.pop("frame", MISSION_FRAME), **kw)


class Plan:
    """Builds a plan numbered for the flavour (ArduPilot's item 0 is home)."""

    def __init__(self, h: Harness) -> None:
        self.ap = h.ap
        self.px4 = h.ap.flavour == "px4"
        self.n0, self.e0 = h.ap.pos[0], h.ap.pos[1]
        self.items: list = []
        if not self.px4:
            lat, lon = self.ap.latlon(self.n0, self.e0)
            self.items.append(item(0, M.MAV_CMD_NAV_WAYPOINT, lat, lon, 0.0))

    def add(self, make) -> int:
        seq = len(self.items)
        self.items.append(make(seq))
        return seq

    def takeoff(self, alt: float = 5.0) -> int:
        return self.add(lambda s: item(s, M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, alt))

    def wp(self, dn: float, de: float, alt: float = 5.0) -> int:
        lat, lon = self.ap.latlon(self.n0 + dn, self.e0 + de)
        return self.add(lambda s: item(s, M.MAV_CMD_NAV_WAYPOINT, lat, lon, alt, p2=1.0))

    def do(self, cmd: int, **kw) -> int:
        return self.add(lambda s: _do(s, cmd, **kw))


def _start_auto(h: Harness) -> None:
    ap = h.ap
    h.run(ap.scenario.vehicle.prearm_delay_s + 0.05)
    if ap.flavour == "px4":
        assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_ACCEPTED
        assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    else:
        assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
        assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED


def _fly(h: Harness, plan: Plan, max_s: float, sample=None) -> None:
    """Upload, start, fly until the mission ends (calling ``sample()`` every step)."""
    assert upload(InProcess(h), plan.items).type == M.MAV_MISSION_ACCEPTED
    _start_auto(h)

    def step() -> bool:
        if sample is not None:
            sample()
        return bool(h.events("mission_finished"))

    assert h.run_until(step, max_s), (h.ap.mode, h.ap.pos, _reached(h))
    assert h.ap.counters.get("handler_errors", 0) == 0


def _reached(h: Harness) -> list[int]:
    return [m.seq for _, m in h.messages("MISSION_ITEM_REACHED")]


def _reached_at(h: Harness) -> dict[int, float]:
    out: dict[int, float] = {}
    for ev in h.events("mission_item_reached"):
        out.setdefault(ev["seq"], ev["t_s"])
    return out


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_do_change_speed_sets_the_speed_of_the_following_legs(flavour):
    """5 m/s (the vehicle's limit) on the first leg, 2 m/s after DO_CHANGE_SPEED 2; then
    DO_CHANGE_SPEED -1: PX4 goes back to its default, ArduPilot keeps 2 m/s."""
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    w1 = p.wp(40, 0)
    p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=2.0)
    w2 = p.wp(80, 0)
    p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=-1.0)
    w3 = p.wp(120, 0)
    ap = h.ap
    speeds: dict[int, list[float]] = {w1: [], w2: [], w3: []}

    def sample() -> None:
        seq = ap.mission.current_seq
        north = ap.pos[0] - p.n0
        # The middle of each leg (away from the accelerations at its ends).
        mids = {w1: (15, 30), w2: (55, 70), w3: (95, 110)}
        if seq in speeds and mids[seq][0] < north < mids[seq][1]:
            speeds[seq].append(math.hypot(ap.vel[0], ap.vel[1]))

    _fly(h, p, 200.0, sample)
    assert all(len(v) > 100 for v in speeds.values())
    assert min(speeds[w1]) == pytest.approx(5.0, abs=0.05)
    assert max(speeds[w2]) == pytest.approx(2.0, abs=0.02) and min(speeds[w2]) > 1.95
    leg3 = 5.0 if flavour == "px4" else 2.0  # PX4 reset_cruising_speed; AP: <= 0 changes nothing
    assert min(speeds[w3]) == pytest.approx(leg3, abs=0.05) and max(speeds[w3]) < leg3 + 0.05
    assert _reached(h) == list(range(0 if flavour == "px4" else 1, len(p.items)))


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_do_jump_repeats_the_loop_n_times_in_reached_order(flavour):
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    t = p.takeoff()
    a = p.wp(15, 0)
    b = p.wp(15, 15)
    j = p.do(M.MAV_CMD_DO_JUMP, p1=float(a), p2=2.0)
    c = p.wp(0, 15)
    _fly(h, p, 200.0)
    # The loop flown 1 + 2 times; the jump itself is never current nor reached.
    assert _reached(h) == [t, a, b, a, b, a, b, c]
    assert j not in [m.seq for _, m in h.messages("MISSION_CURRENT")]
    if flavour == "ardupilot":  # AP_Mission::increment_jump_times_run
        assert f"Mission: {j} Jump 1/2" in h.ap.statustexts
        assert f"Mission: {j} Jump 2/2" in h.ap.statustexts


def test_ardupilot_jump_forever_and_to_a_missing_target():
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    a = p.wp(10, 0)
    b = p.wp(10, 10)
    p.do(M.MAV_CMD_DO_JUMP, p1=float(a), p2=-1.0)  # AP_MISSION_JUMP_REPEAT_FOREVER
    assert upload(InProcess(h), p.items).type == M.MAV_MISSION_ACCEPTED
    _start_auto(h)
    assert h.run_until(lambda: _reached(h).count(b) >= 4, 200.0)
    assert not h.events("mission_finished")
    # A jump to an item that does not exist ends the mission there (get_next_cmd: invalid target).
    h2 = Harness(flavour="ardupilot")
    h2.run(0.1)
    p2 = Plan(h2)
    t = p2.takeoff()
    p2.do(M.MAV_CMD_DO_JUMP, p1=40.0, p2=1.0)
    p2.wp(10, 0)
    _fly(h2, p2, 60.0)
    assert _reached(h2) == [t]


def test_a_loop_of_commands_only_neither_hangs_nor_crashes():
    """PX4: 500 jumps over a DO_CHANGE_SPEED alone, one pass over the mission per step, then
    the waypoint; ArduPilot: a forever loop without a navigation command ends the mission
    (AP_Mission::advance_current_nav_cmd gives up after 255 items)."""
    h = Harness(flavour="px4")
    h.run(0.1)
    p = Plan(h)
    t = p.takeoff()
    cs = p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=3.0)
    p.do(M.MAV_CMD_DO_JUMP, p1=float(cs), p2=500.0)
    w = p.wp(10, 0)
    _fly(h, p, 120.0)
    assert _reached(h) == [t] + [cs] * 501 + [w]
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    t = p.takeoff()
    cs = p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=3.0)
    p.do(M.MAV_CMD_DO_JUMP, p1=float(cs), p2=-1.0)
    p.wp(10, 0)
    _fly(h, p, 60.0)
    assert _reached(h) == [t]


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_nav_delay_holds_at_the_last_waypoint_for_its_time(flavour):
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    w1 = p.wp(20, 0)
    d = p.do(M.MAV_CMD_NAV_DELAY, p1=6.0, p2=-1.0, p3=-1.0, p4=-1.0)
    w2 = p.wp(20, 20)
    ap = h.ap
    during: list[tuple[float, float]] = []

    def sample() -> None:
        if ap.mission.current_seq == d:
            during.append((ap.pos[0] - p.n0, ap.pos[1] - p.e0))

    _fly(h, p, 120.0, sample)
    at = _reached_at(h)
    assert at[d] - at[w1] == pytest.approx(6.0, abs=0.02)  # vehicle time, one step
    # Held at the waypoint: reached within its radius (PX4 the item's 1 m, ArduPilot
    # WPNAV_RADIUS 2 m, still moving), then settled on it.
    dist = [math.hypot(n - 20, e) for n, e in during]
    assert max(dist) < (1.2 if flavour == "px4" else 2.6) and dist[-1] < 0.3
    assert at[w2] > at[d]
    if flavour == "ardupilot":
        assert "Delaying 6 sec" in ap.statustexts


def test_ardupilot_condition_delay_holds_back_the_next_command_not_the_vehicle():
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    w1 = p.wp(10, 0)
    cd = p.do(M.MAV_CMD_CONDITION_DELAY, p1=4.0)
    cs = p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=2.0)
    w2 = p.wp(100, 0)
    ap = h.ap
    track: list[tuple[float, float, float]] = []  # t, north, speed

    def sample() -> None:
        if ap.mission.current_seq == w2:
            track.append((ap.t_s, ap.pos[0] - p.n0, math.hypot(ap.vel[0], ap.vel[1])))

    _fly(h, p, 200.0, sample)
    at = _reached_at(h)
    # Started with w2, verified 4 s later (ModeAuto::verify_wait_delay), then the speed change.
    assert at[cd] - at[w1] == pytest.approx(4.0, abs=0.02)
    assert at[cs] == pytest.approx(at[cd], abs=0.02)
    before = [s for t, _, s in track if at[w1] + 2.5 < t < at[cd]]
    after = [s for t, n, s in track if at[cd] + 3.0 < t and n < 90]
    assert before and min(before) > 4.5  # flying on at full speed while the condition runs
    assert after and max(after) < 2.02
    assert _reached(h) == [1, w1, cd, cs, w2]


def test_ardupilot_condition_distance_waits_until_near_the_next_waypoint():
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    p.wp(10, 0)
    cd = p.do(M.MAV_CMD_CONDITION_DISTANCE, p1=15.0)
    cs = p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=1.0)
    w2 = p.wp(70, 0)
    ap = h.ap
    at_cd: list[float] = []

    def sample() -> None:
        if not at_cd and any(e["seq"] == cd for e in h.events("mission_item_reached")):
            at_cd.append(ap.pos[0] - p.n0)

    _fly(h, p, 200.0, sample)
    assert _reached(h) == [1, 2, cd, cs, w2]
    # ModeAuto::verify_within_distance: verified once nearer than 15 m to the waypoint (a
    # step at 5 m/s is 5 cm), and only then the speed change ran.
    assert 70 - at_cd[0] == pytest.approx(15.0, abs=0.1)


def test_ardupilot_command_after_the_last_navigation_item_is_started_not_reported():
    """AP_Mission::advance_current_nav_cmd starts the first DO_ item it meets, then finds no
    navigation command and completes the mission: DO_SET_HOME acts, no MISSION_ITEM_REACHED."""
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    t = p.takeoff()
    w = p.wp(12, 0)
    sh = p.do(M.MAV_CMD_DO_SET_HOME, p1=1.0)
    p.do(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=1.0)
    _fly(h, p, 60.0)
    assert _reached(h) == [t, w]
    (ev,) = h.events("home_set")
    assert ev["seq"] == sh and ev["north_m"] - p.n0 == pytest.approx(12.0, abs=2.1)
    assert [e["seq"] for e in h.events("mission_command")] == [sh]  # the second never starts


def test_px4_feasibility_rejects_a_mission_with_condition_delay():
    h = Harness(flavour="px4")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    p.wp(10, 0)
    p.do(M.MAV_CMD_CONDITION_DELAY, p1=4.0)
    p.wp(20, 0)
    # The protocol stores it; FeasibilityChecker::checkMissionItemValidity refuses it.
    assert upload(InProcess(h), p.items).type == M.MAV_MISSION_ACCEPTED
    assert "Mission rejected: item 3: unsupported cmd: 112" in h.ap.statustexts
    h.run(2.0)
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert h.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED
    # Without the condition the same plan flies.
    p.items = p.items[:2] + [item(2, M.MAV_CMD_NAV_WAYPOINT, *h.ap.latlon(p.n0 + 20, p.e0), 5.0)]
    assert upload(InProcess(h), p.items).type == M.MAV_MISSION_ACCEPTED
    assert h.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize("here", [True, False])
def test_do_set_home_moves_where_rtl_returns(flavour, here):
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    p.wp(25, 10)
    if here:  # param1 = 1: the current position
        p.do(M.MAV_CMD_DO_SET_HOME, p1=1.0)
        home = (25.0, 10.0)
    else:  # a given location (PX4 takes the item in the mission frame only)
        home = (-15.0, 30.0)
        lat, lon = h.ap.latlon(p.n0 + home[0], p.e0 + home[1])
        frame = MISSION_FRAME if flavour == "px4" else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        p.add(lambda s: item(s, M.MAV_CMD_DO_SET_HOME, lat, lon, 0.0, frame=frame))
    p.wp(0, 30)
    p.add(lambda s: item(s, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, frame=MISSION_FRAME))
    ap = h.ap
    assert upload(InProcess(h), p.items).type == M.MAV_MISSION_ACCEPTED
    _start_auto(h)
    assert h.run_until(lambda: ap.on_ground and len(_reached(h)) > 2, 240.0), (ap.mode, ap.pos)
    (ev,) = h.events("home_set")
    if here:  # where it was when the waypoint counted as reached (within its radius)
        assert math.hypot(ev["north_m"] - p.n0 - 25.0, ev["east_m"] - p.e0 - 10.0) < 2.1
        home = (ev["north_m"] - p.n0, ev["east_m"] - p.e0)
    assert math.hypot(ap.pos[0] - p.n0 - home[0], ap.pos[1] - p.e0 - home[1]) < 0.5
    homes = [m for _, m in h.messages("HOME_POSITION")]
    lat, lon = ap.latlon(p.n0 + home[0], p.e0 + home[1])
    assert any(abs(m.latitude - lat * 1e7) < 2 and abs(m.longitude - lon * 1e7) < 2 for m in homes)


def test_ardupilot_condition_yaw_turns_and_completes_within_two_degrees():
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    w1 = p.wp(0, 5)
    cy = p.do(M.MAV_CMD_CONDITION_YAW, p1=120.0, p2=30.0, p3=1.0, p4=0.0)
    p.add(lambda s: item(s, M.MAV_CMD_NAV_LOITER_TIME, *h.ap.latlon(p.n0, p.e0 + 5), 5.0, p1=8.0))
    ap = h.ap
    yaws: list[float] = []
    _fly(h, p, 120.0, lambda: yaws.append(math.degrees(ap.yaw_rad)))
    at = _reached_at(h)
    # 120 deg at the item's 30 deg/s: 4 s and the 0.3 s approach; done within 2 degrees.
    assert 4.0 < at[cy] - at[w1] < 5.5
    assert yaws[-1] == pytest.approx(120.0, abs=2.0)


def test_unsupported_items_are_refused_at_upload_as_each_flavour_does():
    # PX4 parse_mavlink_mission_item: CONDITION_YAW and LOITER_TURNS are not mission commands.
    for cmd, frame in ((M.MAV_CMD_CONDITION_YAW, MISSION_FRAME), (M.MAV_CMD_NAV_LOITER_TURNS, 6)):
        h = Harness(flavour="px4")
        h.run(0.1)
        p = Plan(h)
        p.takeoff()
        p.add(lambda s, c=cmd, f=frame: item(s, c, 0.0, 0.0, 5.0, frame=f, p1=2.0))
        assert upload(InProcess(h), p.items).type == M.MAV_MISSION_UNSUPPORTED
        assert h.ap.mission.mission == []
    # AP_Mission::mavlink_int_to_mission_cmd: a command it does not convert.
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    p.do(M.MAV_CMD_DO_SET_MODE, p1=1.0)
    assert upload(InProcess(h), p.items).type == M.MAV_MISSION_UNSUPPORTED


def test_ardupilot_navigation_item_not_modelled_is_passed_over_not_hung():
    """NAV_GUIDED_ENABLE is accepted (AP_Mission converts it) but not flown here: reported
    reached at once (as Copter's verify_nav_guided_enable does for param1 0), then on."""
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    g = p.add(lambda s: item(s, M.MAV_CMD_NAV_GUIDED_ENABLE, 0.0, 0.0, 0.0, frame=MISSION_FRAME))
    w = p.wp(10, 0)
    _fly(h, p, 60.0)
    assert _reached(h) == [1, g, w]
    assert [e["seq"] for e in h.events("mission_item_not_flown")] == [g]


@pytest.mark.parametrize("ccw", [False, True])
def test_ardupilot_loiter_turns_flies_to_the_edge_then_circles_n_turns(ccw):
    h = Harness(flavour="ardupilot")
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    centre = (25.0, 0.0)
    radius = 8.0
    lat, lon = h.ap.latlon(p.n0 + centre[0], p.e0 + centre[1])
    r3 = -radius if ccw else radius
    lt = p.add(lambda s: item(s, M.MAV_CMD_NAV_LOITER_TURNS, lat, lon, 5.0, p1=2.0, p3=r3))
    w = p.wp(0, 0)
    ap = h.ap
    track: list[tuple[float, float, float]] = []  # t, north, east about the centre

    def sample() -> None:
        if ap.mission.current_seq == lt:
            track.append((ap.t_s, ap.pos[0] - p.n0 - centre[0], ap.pos[1] - p.e0 - centre[1]))

    _fly(h, p, 200.0, sample)
    assert _reached(h) == [1, lt, w]
    # The start is 25 m south of the centre: the closest point of the circle, flown to
    # first, is due south of it.
    on_circle = [(t, n, e) for t, n, e in track if abs(math.hypot(n, e) - radius) < 0.6]
    t_edge, n_edge, e_edge = on_circle[0]
    assert n_edge == pytest.approx(-radius, abs=0.6) and abs(e_edge) < 0.5
    circling = [(t, n, e) for t, n, e in track if t >= t_edge + 3.0]
    assert all(abs(math.hypot(n, e) - radius) < 0.6 for _, n, e in circling)
    # The angle flown: two turns, in the item's direction (clockwise seen from above:
    # north towards east, bearing increasing).
    total = 0.0
    for (_, n0, e0), (_, n1, e1) in zip(track, track[1:], strict=False):
        if math.hypot(n0, e0) > radius - 1.0:
            total += (math.atan2(e1, n1) - math.atan2(e0, n0) + math.pi) % (2 * math.pi) - math.pi
    turns = total / (2 * math.pi)
    assert turns == pytest.approx(-2.0 if ccw else 2.0, abs=0.15)
    # At CIRCLE_RATE 20 deg/s (8 m: within min(WPNAV_SPEED, sqrt(0.5 accel r)) / r): 36 s.
    assert track[-1][0] - t_edge == pytest.approx(36.0, abs=2.5)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_do_set_roi_location_turns_the_vehicle_to_face_it(flavour):
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    roi = (0.0, -30.0)  # due west of the start
    lat, lon = h.ap.latlon(p.n0 + roi[0], p.e0 + roi[1])
    frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    p.add(lambda s: item(s, M.MAV_CMD_DO_SET_ROI_LOCATION, lat, lon, 0.0, frame=frame))
    p.add(lambda s: item(s, M.MAV_CMD_NAV_LOITER_TIME, *h.ap.latlon(p.n0, p.e0), 5.0, p1=5.0))
    _fly(h, p, 60.0)
    assert math.degrees(h.ap.yaw_rad) == pytest.approx(-90.0, abs=2.0)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_parameters_neither_crash_nor_hang(flavour, bad):
    """Every command flown here with NaN / infinite params: the mission goes on past them
    (a jump with no target that exists ends it, as a jump out of the mission does)."""
    h = Harness(flavour=flavour)
    h.run(0.1)
    p = Plan(h)
    p.takeoff()
    cmds = [M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_SET_ROI, M.MAV_CMD_NAV_DELAY]
    if flavour == "ardupilot":
        cmds += [M.MAV_CMD_CONDITION_DELAY, M.MAV_CMD_CONDITION_YAW]
    for cmd in cmds:
        p.do(cmd, p1=bad, p2=bad, p3=bad, p4=bad)
    w = p.wp(8, 0)
    if flavour == "ardupilot":  # LOITER_TURNS needs a place (a finite altitude)
        lat, lon = h.ap.latlon(p.n0 + 8, p.e0)
        p.add(lambda s: item(s, M.MAV_CMD_NAV_LOITER_TURNS, lat, lon, 5.0, p1=bad, p2=bad, p3=bad))
    p.do(M.MAV_CMD_DO_JUMP, p1=bad, p2=bad)
    w2 = p.wp(0, 0)
    _fly(h, p, 120.0)
    assert w in _reached(h) and w2 not in _reached(h)


class _OverUdp:
    """mission_util's transfer interface over a ``UdpClient`` (waits are on messages)."""

    def __init__(self, c) -> None:
        self.c = c
        self.mark = 0

    def send(self, msg) -> None:
        self.mark = len(self.c.log)
        self.c.send(msg)

    def wait(self, pred, max_s: float = 10.0):
        found: list = []

        def seen() -> bool:
            found.extend(m for _, m in self.c.log[self.mark :] if pred(m))
            return bool(found)

        self.c.wait(seen, 60.0, "a mission-protocol answer")
        return found[0]


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_survey_plan_over_udp_in_lockstep(flavour, tmp_path):
    """The SITL process in --lockstep, the plan uploaded over UDP: a speed change and a jump
    come back in MISSION_ITEM_REACHED order as each flavour reports them."""
    from sitl_util import UdpClient

    c = UdpClient()
    try:
        c.start("--lockstep", "--lockstep-idle-s", "60", "--autopilot", flavour, tmp_path=tmp_path)
        c.stream = (0.0, 0.0, 0.0)  # echoes vehicle time: the SITL runs as fast as the client
        c.connect()
        c.wait(lambda: "GLOBAL_POSITION_INT" in c.last, 20, "a position")
        gp = c.last["GLOBAL_POSITION_INT"]
        lat0, lon0 = gp.lat * 1e-7, gp.lon * 1e-7
        r = 6378137.0

        def at(dn: float, de: float) -> tuple[float, float]:
            return lat0 + math.degrees(dn / r), lon0 + math.degrees(de / (r * math.cos(math.radians(lat0))))

        items = [] if flavour == "px4" else [item(0, M.MAV_CMD_NAV_WAYPOINT, lat0, lon0, 0.0)]
        k = len(items)
        items += [
            item(k, M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0),
            item(k + 1, M.MAV_CMD_NAV_WAYPOINT, *at(15, 0), 5.0, p2=1.0),
            _do(k + 2, M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=2.0),
            item(k + 3, M.MAV_CMD_NAV_WAYPOINT, *at(15, 15), 5.0, p2=1.0),
            _do(k + 4, M.MAV_CMD_DO_JUMP, p1=float(k + 1), p2=1.0),
            item(k + 5, M.MAV_CMD_NAV_WAYPOINT, *at(0, 15), 5.0, p2=1.0),
        ]
        assert upload(_OverUdp(c), items).type == M.MAV_MISSION_ACCEPTED
        c.wait(lambda: c.vehicle_ms > 2000, 30, "pre-arm")
        if flavour == "px4":
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_ACCEPTED
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        else:
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED

        def reached() -> list[int]:
            return [m.seq for _, m in c.log if m.get_type() == "MISSION_ITEM_REACHED"]

        c.wait(lambda: k + 5 in reached(), 240, "the last waypoint")
        loop = [k + 1, k + 2, k + 3]  # A, the speed change (reported on both), B
        assert reached() == [k] + loop + loop + [k + 5]
        cur = {m.seq for _, m in c.log if m.get_type() == "MISSION_CURRENT"}
        assert k + 4 not in cur  # the jump is never current
    finally:
        c.close()
