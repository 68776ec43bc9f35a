"""Lockstep flights on the onboard anemometer served on the SITL's companion port: the same
seed flown twice is the same flight, byte for byte, although the anemometer's datagrams reach
the pilot on their own socket, read by a thread, in wall time (the pilot orders them by the
sim time they carry, not by when they arrive)."""

from __future__ import annotations

import json
import math
import socket
import threading
from pathlib import Path

import pytest
from test_fly_sitl import write_files
from test_odour_input import Clock

from plume_common import dataconf
from plume_pilot.flight import fly_mission
from plume_pilot.mission import load_mission
from plume_pilot.sensors import MalformedReading, OdourVehicle, Reading, UdpOdourSource, parse_datagram
from plume_pilot.sensors.wind import format_wind_datagram, parse_wind_datagram
from plume_pilot.vehicle.fake import FakeVehicle
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.anemometer import AnemometerPort
from sim.sitl.autopilot import SitlAutopilot
from sim.sitl.process import SitlProcess, read_truth
from sim.sitl.scenario import Scenario

# The autopilot sends no wind at all: the flight is flown on the anemometer alone.
ANEMOMETER_ONLY = {"sensors": {"wind_source": "anemometer"}, "faults": {"wind_silent_after_s": 0.0}}
# As a campaign flight: a loaded machine must not make the SITL run on without the pilot.
IDLE_S = 30.0
WAIT_S = 5.0  # wall timeout for a datagram to cross the loopback


def fly_on_the_anemometer(tmp: Path, seed: int, max_time_s: float = 25.0) -> tuple[bytes, list[str], dict]:
    """One lockstep flight as the campaign flies it (pilot binds, SITL sends to it, anemometer
    on a free loopback port): trajectory.csv's bytes, truth.jsonl's lines but the final one,
    the pilot's anemometer counts."""
    tmp.mkdir(parents=True, exist_ok=True)
    sp, mp = write_files(tmp, ANEMOMETER_ONLY, {"max_mission_time_s": max_time_s})
    backend = MavlinkVehicle("udpin:127.0.0.1:0", lockstep=True)
    port = backend.open()
    wind = UdpOdourSource("127.0.0.1", 0, parse=parse_wind_datagram, what="wind", warn=lambda _t: None)
    vehicle = OdourVehicle(backend, None, wind=wind)
    sitl = SitlProcess(
        sp,
        port,
        lockstep=True,
        idle_s=IDLE_S,
        seed=seed,
        truth=tmp / "truth.jsonl",
        log=tmp / "sitl.log",
        duration_s=max_time_s + 60.0,
        anemometer=f"udp:127.0.0.1:{wind.address[1]}",
    )
    log = tmp / "log"
    with sitl:
        res = fly_mission(load_mission(mp), vehicle, log, quiet=True)
    states, events, final = read_truth(tmp / "truth.jsonl")
    assert final is not None and final["link"]["lockstep_idle"] == 0  # never ran on alone
    assert res.summary["wind_source"]["readings"] > 100
    lines = (tmp / "truth.jsonl").read_text().splitlines()
    return (log / "trajectory.csv").read_bytes(), lines[:-1], res.summary["wind_source"]


def test_two_lockstep_flights_on_the_anemometer_are_the_same_flight(tmp_path: Path) -> None:
    a_csv, a_truth, a_wind = fly_on_the_anemometer(tmp_path / "a", seed=7)
    b_csv, b_truth, b_wind = fly_on_the_anemometer(tmp_path / "b", seed=7)
    assert len(a_truth) > 50 and a_csv.count(b"\n") > 200
    assert a_csv == b_csv
    assert a_truth == b_truth
    assert a_wind["late"] == 0 and b_wind["late"] == 0


# ---------------------------------------------------------------- the datagram's next_t_s
@pytest.mark.parametrize(
    "raw, want",
    [
        (b'{"value": 1, "t_s": 2.0, "next_t_s": 2.1}', Reading(1.0, 2.0, 2.1)),
        (b'{"value": 1, "t_s": 2.0, "next_t_s": null}', Reading(1.0, 2.0, math.inf)),
        (b'{"value": 1, "t_s": 2.0}', Reading(1.0, 2.0)),  # a sensor on its own clock
    ],
)
def test_next_t_s_marks_a_sim_clocked_reading(raw: bytes, want: Reading) -> None:
    assert parse_datagram(raw) == want


@pytest.mark.parametrize(
    "raw",
    [
        b'{"value": 1, "next_t_s": 2.1}',
        b'{"value": 1, "t_s": 2.0, "next_t_s": 2.0}',
        b'{"value": 1, "t_s": 2, "next_t_s": "x"}',
    ],
)
def test_malformed_next_t_s(raw: bytes) -> None:
    with pytest.raises(MalformedReading):
        parse_datagram(raw)


def test_wind_datagram_round_trip_with_next_t_s() -> None:
    assert parse_wind_datagram(format_wind_datagram(0.5, 2.0, 3.0, 3.1)) == Reading((0.5, 2.0), 3.0, 3.1)
    assert parse_wind_datagram(format_wind_datagram(0.5, 2.0, 3.0, math.inf)).next_t_s == math.inf


# ---------------------------------------------------------------- the SITL's schedule
def _served(tmp: Path, anemometer: dict, steps: int) -> list[dict]:
    """Every datagram the SITL's anemometer port sends over ``steps`` autopilot steps."""
    sp, _ = write_files(tmp, {"sensors": {"wind_source": "anemometer", "anemometer": anemometer}})
    ap = SitlAutopilot(dataconf.load(Scenario, sp), "px4", seed=3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(5.0)
        port = AnemometerPort(ap, *rx.getsockname())
        got: list[dict] = []
        try:
            for _ in range(steps):
                ap.step()
                port.tick()
                while len(got) < port.sent:
                    got.append(json.loads(rx.recv(2048)))
        finally:
            port.close()
    return got


@pytest.mark.parametrize("rate_hz", [10.0, 30.0, 100.0])
def test_each_datagram_names_the_sim_time_of_the_next(tmp_path: Path, rate_hz: float) -> None:
    # 30 Hz is no whole number of 10 ms steps: the next reading is the first step at or after it.
    got = _served(tmp_path, {"rate_hz": rate_hz, "silent_after_s": 0.5}, steps=80)
    assert len(got) > 4
    assert [g["next_t_s"] for g in got[:-1]] == [g["t_s"] for g in got[1:]]
    assert got[-1]["t_s"] < 0.5 and got[-1]["next_t_s"] is None  # then silent: none is due


def test_a_never_silent_anemometer_always_names_its_next(tmp_path: Path) -> None:
    got = _served(tmp_path, {"rate_hz": 10.0}, steps=35)
    assert [g["t_s"] for g in got] == [0.01, 0.1, 0.2, 0.3]
    assert got[-1]["next_t_s"] == 0.4


# ---------------------------------------------------------------- the reader in lockstep
@pytest.fixture
def wind_rx():
    src = UdpOdourSource("127.0.0.1", 0, parse=parse_wind_datagram, what="wind", warn=lambda _t: None)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield src, (lambda *a: tx.sendto(format_wind_datagram(*a), src.address))
    tx.close()
    src.close()


def test_lockstep_orders_sim_clocked_readings_by_their_stamps(wind_rx) -> None:
    src, send = wind_rx
    send(0.0, 1.0, 0.01, 0.11)  # before start: kept, its stamp needs no clock
    send(9.0, 9.0)  # a sensor on its own clock before start: discarded, as free-running
    clock = Clock()
    clock.t_s = 5.0  # never used for a sim-clocked reading
    src.start(clock, lockstep=True)
    assert src.stats()["discarded_at_start"] == 1 and src.sim_clocked
    send(0.0, 2.0, 0.11, 0.21)
    send(0.0, 3.0, 0.21, 0.31)  # the simulator's lead: stamped after the pilot's time
    assert src.wait_for_readings(3, WAIT_S)
    assert src.at(0.005) is None
    assert src.at(0.10) == (0.01, (0.0, 1.0)) and src.at(0.11) == (0.11, (0.0, 2.0))
    assert src.latest() == (0.21, (0.0, 3.0))
    assert src.wait_due(0.3, WAIT_S)  # due next at 0.31
    assert src.stats()["late"] == 0


def test_wait_due_waits_for_the_reading_due_and_counts_one_that_never_comes(wind_rx) -> None:
    src, send = wind_rx
    src.start(Clock(), lockstep=True)
    assert src.wait_due(10.0, 0.0)  # nothing sim-clocked yet: nothing known to be due
    send(0.0, 1.0, 0.01, 0.11)
    assert src.wait_for_readings(1, WAIT_S)
    done: list[bool] = []
    waiter = threading.Thread(target=lambda: done.append(src.wait_due(0.11, WAIT_S)))
    waiter.start()
    waiter.join(0.2)
    assert not done  # still waiting: the reading due at 0.11 has not come
    send(0.0, 2.0, 0.11, 0.21)
    waiter.join(WAIT_S)
    assert done == [True] and src.at(0.11) == (0.11, (0.0, 2.0))
    # The reading due at 0.21 never comes (a lost datagram): late once, not waited for again.
    assert not src.wait_due(0.25, 0.05)
    assert not src.wait_due(0.3, WAIT_S)
    assert src.stats()["late"] == 1
    send(0.0, 3.0, 0.31, math.inf)  # the last reading: none is due after it
    assert src.wait_for_readings(3, WAIT_S)
    assert src.wait_due(100.0, 0.0) and src.stats()["late"] == 1


def test_free_running_sim_clocked_readings_are_stamped_on_arrival(wind_rx) -> None:
    src, send = wind_rx
    clock = Clock()
    send(0.0, 1.0, 0.01, 0.11)
    src.start(clock)
    assert src.stats()["discarded_at_start"] == 1
    clock.t_s = 7.0
    send(0.0, 2.0, 0.11, 0.21)
    assert src.wait_for_readings(1, WAIT_S)
    assert src.latest() == (7.0, (0.0, 2.0)) and not src.sim_clocked
    assert src.wait_due(100.0, 0.0)  # nothing to wait for


class _LockstepFake(FakeVehicle):
    """A fake vehicle that says it is in lockstep (as MavlinkVehicle(lockstep=True))."""

    lockstep = True


def test_a_lockstep_vehicle_reads_sim_clocked_odour_at_its_own_time() -> None:
    fake = _LockstepFake(lambda t, ned: 5.0, lambda t, ned: (0.0, 1.0))
    src = UdpOdourSource("127.0.0.1", 0, warn=lambda _t: None)
    v = OdourVehicle(fake, src, due_timeout_s=WAIT_S)
    with v, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        v.connect()
        for t, c, nxt in ((0.5, 1.0, 1.0), (1.0, 3.0, 1.5), (1.5, 7.0, 2.0)):
            tx.sendto(json.dumps({"value": c, "t_s": t, "next_t_s": nxt}).encode(), src.address)
        assert src.wait_for_readings(3, WAIT_S)
        tel = v.wait_until(1.2, 1.0)
        # 1.5 is ahead of the vehicle: not seen yet, nor in the peak.
        assert (tel.odour, tel.odour_age_s) == (3.0, pytest.approx(tel.t_s - 1.0))
        assert v.odour_peak_since(0.0) == 3.0
        assert v.odour_stats()["sim_clocked"] and v.odour_stats()["late"] == 0
