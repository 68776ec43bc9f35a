"""Lockstep flights on the onboard anemometer served on the SITL's companion port: the same
seed flown twice is the same flight, byte for byte, although the anemometer's datagrams reach
the pilot on their own socket, read by a thread, in wall time (the pilot orders them by the
sim time they carry, not by when they arrive)."""

from __future__ import annotations

from pathlib import Path

from test_fly_sitl import write_files

from plume_pilot.flight import fly_mission
from plume_pilot.mission import load_mission
from plume_pilot.sensors import OdourVehicle, UdpOdourSource
from plume_pilot.sensors.wind import parse_wind_datagram
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.process import SitlProcess, read_truth

# The autopilot sends no wind at all: the flight is flown on the anemometer alone.
ANEMOMETER_ONLY = {"sensors": {"wind_source": "anemometer"}, "faults": {"wind_silent_after_s": 0.0}}
# As a campaign flight: a loaded machine must not make the SITL run on without the pilot.
IDLE_S = 30.0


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
