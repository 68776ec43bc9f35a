"""Rules the soak relies on, checked against the autopilots' source (not their docs), and
the SITL's UDP client rule that the junk soak found broken.

* PX4 ``Commander::handle_command`` (src/modules/commander/Commander.cpp, case
  VEHICLE_CMD_NAV_TAKEOFF) only asks ``_user_mode_intention.change(AUTO_TAKEOFF)``, and
  ``UserModeIntention::change`` (UserModeIntention.cpp) "Always allow[s] mode change while
  disarmed": NAV_TAKEOFF while disarmed is ACCEPTED, the mode becomes AUTO.TAKEOFF and the
  vehicle takes off once armed (Commander's own ``commander takeoff`` sends NAV_TAKEOFF,
  then ARM).
* ArduPilot ``GCS_MAVLINK::handle_command_component_arm_disarm`` (libraries/GCS_MAVLink/
  GCS_Common.cpp): ``AP::arming().arm()`` failing, for any reason (pre-arm checks not yet
  passing included), is MAV_RESULT_FAILED, never TEMPORARILY_REJECTED.
"""

from __future__ import annotations

import math
import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

from sim.sitl.link import Packer, UdpEndpoint
from sim.sitl.modes import FlavourMode

NAN = math.nan
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF


def test_px4_takeoff_while_disarmed_is_accepted_and_flies_once_armed():
    h = Harness()
    h.run(2.0)
    home_alt = h.ap.scenario.home.alt_m
    assert h.command(TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, home_alt + 3.0) == mavlink.MAV_RESULT_ACCEPTED
    assert h.ap.mode == FlavourMode.AUTO_TAKEOFF and not h.ap.armed
    h.run(2.0)
    assert h.ap.pos[2] == 0.0  # disarmed: nothing moves
    assert h.command(ARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    h.run(12.0)
    assert abs(-h.ap.pos[2] - 3.0) < 0.1
    assert h.ap.mode == FlavourMode.AUTO_LOITER


def test_px4_set_mode_auto_takeoff_while_disarmed_is_accepted():
    h = Harness()
    h.run(2.0)
    res = h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 2)  # AUTO.TAKEOFF
    assert res == mavlink.MAV_RESULT_ACCEPTED and h.ap.mode == FlavourMode.AUTO_TAKEOFF


def test_ardupilot_arming_before_the_prearm_checks_pass_is_failed():
    h = Harness(flavour="ardupilot")
    h.run(0.2)  # the estimator has not converged yet (scenario prearm_delay_s)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink.MAV_RESULT_ACCEPTED  # GUIDED
    assert h.command(ARM, 1) == mavlink.MAV_RESULT_FAILED
    h.run(2.0)
    assert h.command(ARM, 1) == mavlink.MAV_RESULT_ACCEPTED


def test_px4_arming_before_the_prearm_checks_pass_stays_temporarily_rejected():
    h = Harness()
    h.run(0.2)
    assert h.command(ARM, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _drain(ep: UdpEndpoint, sock: socket.socket, n: int) -> None:
    """Wait (select, bounded) until ``n`` datagrams sent to ``ep`` have been read."""
    import select

    got = 0
    while got < n:
        assert select.select([ep.sock], [], [], 5.0)[0], "datagram never arrived"
        before = ep.codec.counters["frames"] + ep.codec.counters["bad_frames"]
        ep.receive()
        got += ep.codec.counters["frames"] + ep.codec.counters["bad_frames"] - before


def test_udpin_keeps_its_client_against_junk_and_strangers():
    clock = _Clock()
    ep = UdpEndpoint("udpin:127.0.0.1:0", clock=clock)
    client, stranger = _udp(), _udp()
    addr = ("127.0.0.1", ep.sock.getsockname()[1])
    pk = Packer(245, 191)
    hb = pk.pack(pk.mav.heartbeat_encode(18, 8, 0, 0, 4))
    try:
        client.sendto(hb, addr)
        _drain(ep, client, 1)
        assert ep.peer == client.getsockname()
        stranger.sendto(b"\xfd\xff\x00garbage", addr)  # junk: no valid frame
        _drain(ep, stranger, 1)
        assert ep.peer == client.getsockname()
        other = Packer(77, 1)
        stranger.sendto(other.pack(other.mav.heartbeat_encode(6, 8, 0, 0, 4)), addr)
        _drain(ep, stranger, 1)
        assert ep.peer == client.getsockname()  # a valid stranger does not take it either
        clock.t += UdpEndpoint.PEER_TIMEOUT_S + 0.1  # ... until the client has gone silent
        stranger.sendto(other.pack(other.mav.heartbeat_encode(6, 8, 0, 0, 4)), addr)
        _drain(ep, stranger, 1)
        assert ep.peer == stranger.getsockname() and ep.peer_changes == 1
    finally:
        ep.close()
        client.close()
        stranger.close()


def test_codec_counts_frames_lost_per_sender_by_sequence_number():
    ep_codec = UdpEndpoint("udpin:127.0.0.1:0")
    try:
        pk = Packer(245, 191)
        frames = [pk.pack(pk.mav.heartbeat_encode(18, 8, 0, 0, 4)) for _ in range(30)]
        for i, f in enumerate(frames):
            if i not in (5, 6, 20):  # three lost
                ep_codec.codec.feed(f)
        assert ep_codec.codec.source_stats() == {"245:191": {"frames": 27, "lost": 3}}
    finally:
        ep_codec.close()


def test_each_lockstep_stretch_without_the_client_is_a_truth_event():
    # The soak counts flights that are not a function of the seed alone: where the SITL ran
    # on at 1x because the client was silent for LOCKSTEP_IDLE_S (a starved pilot).
    from sim.sitl.io_loop import LOCKSTEP_LEAD_MS, Runner

    h = Harness()
    fake = _Clock()

    def clock() -> float:
        fake.t += 0.05
        return fake.t

    runner = Runner(h.ap, ["udpin:127.0.0.1:0"], lockstep=True, duration_s=2.0, clock=clock)
    client = _udp()
    try:
        port = runner.endpoints[0].sock.getsockname()[1]
        pk = Packer(245, 191)
        client.sendto(pk.pack(pk.mav.heartbeat_encode(18, 8, 0, 0, 4)), ("127.0.0.1", port))
        final = runner.run()  # the client never echoes: one stretch, from 0.1 s to the end
    finally:
        runner.close()
        client.close()
    assert final["t_s"] >= 2.0 - 1e-9 and final["link"]["lockstep_idle"] > 0
    (ev,) = h.events("lockstep_idle")
    assert abs(ev["t_s"] - LOCKSTEP_LEAD_MS / 1000) < 1e-9  # where it waited for the first echo
