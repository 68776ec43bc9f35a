"""Lockstep flights: the backend's rules against a scripted autopilot on loopback (messages
applied only up to the step waited for, TIMESYNC answered when consumed, setpoints sent at
vehicle-time boundaries with the command given before), and two seeded lockstep demo
flights that must be the same flight, byte for byte."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import time

import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as ml  # noqa: E402

from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO, run_demo  # noqa: E402
from plume_pilot.vehicle.mavlink import MavlinkVehicle  # noqa: E402

PX4_LOITER = (4 << 16) | (3 << 24)


class ScriptedAutopilot:
    """Sends hand-made simulator steps to the pilot and collects what the pilot sends."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.peer = ("127.0.0.1", port)
        self.mav = ml.MAVLink(None, 1, 1)
        self.parser = ml.MAVLink(None)
        self.parser.robust_parsing = True
        self.rx: list = []
        self.sent = 0

    def _send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)
        self.sent += 1

    def step(self, t_ms: int) -> None:
        """One simulator step: heartbeat each second, position, odour (= t_ms), TIMESYNC
        request each 100 ms, in the order the bundled SITL sends them."""
        if t_ms % 1000 == 0:
            self._send(
                self.mav.heartbeat_encode(
                    ml.MAV_TYPE_QUADROTOR, ml.MAV_AUTOPILOT_PX4, 1, PX4_LOITER, ml.MAV_STATE_STANDBY
                )
            )
        self._send(self.mav.local_position_ned_encode(t_ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0))
        self._send(self.mav.named_value_float_encode(t_ms, b"ODOR", float(t_ms)))
        if t_ms % 100 == 0:
            self._send(self.mav.timesync_encode(0, t_ms * 1_000_000))

    def received(self, mtype: str) -> list:
        """Everything of type ``mtype`` the pilot sent so far (drains the socket)."""
        while select.select([self.sock], [], [], 0.05)[0]:
            data = self.sock.recv(65535)
            self.rx.extend(m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA")
        return [m for m in self.rx if m.get_type() == mtype]

    def close(self) -> None:
        self.sock.close()


def _wait(pred, timeout_s: float = 10.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "timed out"
        select.select([], [], [], 0.01)


@pytest.fixture
def scripted():
    v = MavlinkVehicle("udpin:127.0.0.1:0", lockstep=True)
    ap = ScriptedAutopilot(v.open())
    yield v, ap
    v.close()
    ap.close()


def test_lockstep_applies_only_the_steps_waited_for(scripted):
    v, ap = scripted
    for t in range(0, 1010, 10):  # a second of steps, all waiting before the pilot looks
        ap.step(t)
    _wait(lambda: len(v.inbox) >= ap.sent)
    v.connect(timeout_s=10)  # up to the first TIMESYNC answer (t = 100 ms)
    tel = v.wait_until(0.5, timeout_s=3.0)
    # The whole step at 500 ms (its odour reading comes after its position) and nothing of
    # 510 ms, although it has long arrived.
    assert tel.t_s == 0.5 and tel.odour == 500.0
    assert v.odour_peak_since(0.0) == 500.0
    # TIMESYNC answered when consumed, not when received: the SITL can run ahead of the
    # pilot by its lead only.
    assert [m.ts1 // 1_000_000 for m in ap.received("TIMESYNC")] == [0, 100, 200, 300, 400, 500]
    assert tel.link_ok and tel.heartbeat_age_s == pytest.approx(0.5)


def test_lockstep_setpoints_at_vehicle_time_boundaries(scripted):
    v, ap = scripted
    for t in range(0, 1010, 10):
        ap.step(t)
    _wait(lambda: len(v.inbox) >= ap.sent)
    v.connect(timeout_s=10)
    v.wait_until(0.5, timeout_s=3.0)
    v.stream.start_session()  # what start_offboard does first
    v.set_velocity(0.5, 0.0, 0.0)
    v.wait_until(0.6, timeout_s=3.0)
    v.set_velocity(0.7, 0.0, 0.0)
    v.wait_until(0.7, timeout_s=3.0)
    sps = [(m.time_boot_ms, round(m.vx, 3)) for m in ap.received("SET_POSITION_TARGET_LOCAL_NED")]
    # One per 40 ms period of vehicle time, stamped with the time consumed; the command in
    # force is the one given before that vehicle time (0.7 only after the wait for 0.6 s).
    assert sps == [(510, 0.5), (520, 0.5), (560, 0.5), (600, 0.5), (640, 0.7), (680, 0.7)]
    # The pilot's heartbeat: once per second of vehicle time, not by the wall clock.
    assert len(ap.received("HEARTBEAT")) == 2  # the one sent on connect, and at t = 100 ms


def test_lockstep_silent_link_ends_the_wait_stalled(scripted):
    v, ap = scripted
    for t in range(0, 210, 10):
        ap.step(t)
    v.connect(timeout_s=10)
    tel = v.wait_until(5.0, timeout_s=0.3)  # nothing more will come
    assert tel.t_s == 0.2
    assert tel.heartbeat_age_s >= 0.3 + 0.2 - 1e-9  # the silence counts in the link's age


def _short_mission(tmp_path, max_time_s: float = 25.0):
    m = yaml.safe_load(DEMO_MISSION.read_text())
    m["max_mission_time_s"] = max_time_s
    p = tmp_path / "mission.yaml"
    p.write_text(yaml.safe_dump(m))
    return p


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_two_seeded_lockstep_demo_flights_are_the_same_flight(tmp_path, autopilot):
    mission = _short_mission(tmp_path)
    runs = [
        run_demo(
            mission, DEMO_SCENARIO, out_dir=tmp_path / n, autopilot=autopilot, seed=5, plot=False, quiet=True
        )
        for n in ("a", "b")
    ]
    a, b = (tmp_path / "a", tmp_path / "b")
    assert runs[0]["pilot"]["outcome"] == "max_time", runs[0]["pilot"]["reason"]
    assert runs[0]["pilot"]["samples"] > 100
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    ta, tb = ((d / "truth.jsonl").read_text().splitlines() for d in (a, b))
    assert ta[:-1] == tb[:-1] and len(ta) > 100  # every state and event record
    fa, fb = (r["truth_final"] for r in runs)
    for f in (fa, fb):
        assert f["link"]["lockstep_idle"] == 0  # the SITL always waited for the pilot
        f["link"].pop("wall_s")
    assert fa == fb
    for r in runs:  # measured, not asserted: vehicle seconds per wall second
        w = r["pilot"]["wall_duration_s"]
        print(f"{autopilot}: {fa['t_s']:.1f} vehicle s; the pilot's flight took {w:.2f} wall s")


def test_a_udpin_lockstep_sitl_waits_for_its_client(tmp_path):
    # The SITL binds a free port (reported in the port file) and starts its clock only when a
    # client is heard: a client that comes late still gets the flight from t = 0, and the
    # SITL never ran ahead on its own (lockstep_idle 0).
    from sim.sitl.process import SitlProcess, read_truth

    truth = tmp_path / "truth.jsonl"
    with SitlProcess(
        DEMO_SCENARIO,
        url="udpin:127.0.0.1:0",
        lockstep=True,
        port_file=tmp_path / "port",
        truth=truth,
        duration_s=1.0,
        log=tmp_path / "sitl.log",
    ) as sitl:
        port = sitl.wait_port()
        with pytest.raises(subprocess.TimeoutExpired):
            sitl.proc.wait(timeout=1.5)  # no client: it must neither run nor end (--duration 1)
        v = MavlinkVehicle(f"udpout:127.0.0.1:{port}", lockstep=True, tlog=tmp_path / "f.tlog")
        try:
            v.connect(timeout_s=20)
            assert v.state.seen >= {"LOCAL_POSITION_NED"}
            tel = v.wait_until(0.9, timeout_s=10.0)
            assert tel.t_s >= 0.9
        finally:
            v.close()
        assert sitl.proc.wait(timeout=30) == 0
    log = mavutil.mavlink_connection(str(tmp_path / "f.tlog"))
    first = log.recv_match(type="LOCAL_POSITION_NED")
    assert first.time_boot_ms == 10  # the first step (10 ms): nothing went to nobody before
    states, events, final = read_truth(truth)
    assert final["t_s"] == pytest.approx(1.0)
    assert final["link"]["lockstep_idle"] == 0


def test_campaign_flights_give_a_stalled_pilot_more_than_the_sitl_default():
    # A loaded machine may stall the pilot for more than the SITL's default 1 s of wall; a
    # campaign flight must wait rather than fly on without it (its seed alone decides it).
    from plume_pilot.bundled_sitl import LOCKSTEP_IDLE_S
    from sim.sitl.process import SitlProcess

    cmd = SitlProcess(DEMO_SCENARIO, 14550, lockstep=True, idle_s=LOCKSTEP_IDLE_S).cmd
    assert cmd[cmd.index("--lockstep-idle-s") + 1] == "30.0" and LOCKSTEP_IDLE_S > 1.0
    assert "--lockstep-idle-s" not in SitlProcess(DEMO_SCENARIO, 14550, lockstep=True).cmd
