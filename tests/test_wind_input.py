"""Wind from an onboard anemometer (``plume-pilot fly --wind``): the line and datagram formats
(round trip), malformed and reordered readings (the odour reader's code), the CLI's parse
errors, and flights against the lockstep SITL serving its anemometer on a loopback port
(``plume-pilot sitl --anemometer``): the navigator flies on the anemometer alone, and an
anemometer that falls silent is the wind failsafe (hold), as a silent autopilot wind is.

Senders and readers stay in step by waiting on the source's reading count (with a timeout),
never by sleeping."""

from __future__ import annotations

import csv
import json
import math
import os
import socket
from pathlib import Path

import pytest
from sitl_util import free_udp_port_number
from test_fly_sitl import write_files

from plume_pilot.cli import main
from plume_pilot.sensors import MalformedReading, Reading, UdpOdourSource
from plume_pilot.sensors.input import parse_wind_spec
from plume_pilot.sensors.wind import (
    format_wind_datagram,
    format_wind_line,
    parse_wind_datagram,
    parse_wind_line,
)

WAIT_S = 5.0
SCENARIO_DEMO = Path(__file__).resolve().parents[1] / "missions" / "sitl" / "demo.yaml"


# ---------------------------------------------------------------- formats
@pytest.mark.parametrize("t", [None, 12.5])
@pytest.mark.parametrize("n,e", [(0.0, 2.0), (-1.25, 0.5), (3.1416, -0.0001)])
def test_line_and_datagram_round_trip(n: float, e: float, t: float | None) -> None:
    r = parse_wind_line(format_wind_line(n, e, t).rstrip(b"\n"))
    assert r.value == pytest.approx((n, e), abs=1e-4) and r.sensor_t_s == t
    d = parse_wind_datagram(format_wind_datagram(n, e, t))
    assert d == Reading((n, e), t)


@pytest.mark.parametrize(
    "raw, want",
    [
        (b"0.5 2", Reading((0.5, 2.0))),
        (b"10.0,-1,2.5\r", Reading((-1.0, 2.5), 10.0)),
        (b"\t0 1e-1 ", Reading((0.0, 0.1))),
        (b"", None),
    ],
)
def test_line_format(raw: bytes, want: Reading | None) -> None:
    assert parse_wind_line(raw) == want


@pytest.mark.parametrize(
    "raw",
    [b"1.5", b"1 2 3 4", b"north 2", b"nan 1", b"1 inf", b"1 2\xff", b"1 " * 200],
)
def test_malformed_lines(raw: bytes) -> None:
    with pytest.raises(MalformedReading):
        parse_wind_line(raw)


@pytest.mark.parametrize(
    "raw",
    [
        b"not json",
        b"[1, 2]",
        b'{"north_m_s": 1}',
        b'{"north_m_s": true, "east_m_s": 1}',
        b'{"north_m_s": "1", "east_m_s": 1}',
        b'{"north_m_s": 1, "east_m_s": 1, "t_s": "x"}',
        b'{"value": 1.0}',
        b'{"north_m_s": 1, "east_m_s": 2, "pad": "' + b"x" * 1100 + b'"}',
    ],
)
def test_malformed_datagrams(raw: bytes) -> None:
    with pytest.raises(MalformedReading):
        parse_wind_datagram(raw)


def test_nan_in_json_is_malformed() -> None:
    with pytest.raises(MalformedReading):
        parse_wind_datagram(b'{"north_m_s": NaN, "east_m_s": 1}')


@pytest.mark.parametrize("text", ["bogus", "udp:0.0.0.0:0", "udp:host", "serial:", "udp:1.2.3.4:70000"])
def test_bad_wind_spec_names_wind(text: str) -> None:
    with pytest.raises(ValueError, match=r"^wind: "):
        parse_wind_spec(text)


@pytest.mark.parametrize("text", ["bogus", "udp:0.0.0.0:0", "serial:"])
def test_cli_bad_wind_is_exit_2_naming_it(text: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        main(["fly", "--wind", text])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--wind" in err and repr(text) in err


def test_cli_wind_port_taken_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        rc = main(["fly", "--wind", f"udp:127.0.0.1:{port}", "--log", str(tmp_path), "--quiet"])
    assert rc == 2
    assert f"--wind udp:127.0.0.1:{port}: cannot open" in capsys.readouterr().err


# ---------------------------------------------------------------- the reader (the odour's code)
class Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


def test_udp_wind_source_stamps_drops_malformed_and_reordered() -> None:
    warns: list[str] = []
    src = UdpOdourSource("127.0.0.1", 0, parse=parse_wind_datagram, what="wind", warn=warns.append)
    clock = Clock()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        src.start(clock)
        clock.t_s = 3.0
        tx.sendto(format_wind_datagram(0.1, 2.0, 10.0), src.address)
        assert src.wait_for_readings(1, WAIT_S)
        tx.sendto(b"garbage", src.address)
        tx.sendto(b'{"north_m_s": 1}', src.address)
        tx.sendto(format_wind_datagram(9.0, 9.0, 9.9), src.address)  # older: reordered, dropped
        clock.t_s = 3.5
        tx.sendto(format_wind_datagram(0.2, 1.9, 10.5), src.address)
        assert src.wait_for_readings(2, WAIT_S)
        assert src.latest() == (3.5, (0.2, 1.9))
        st = src.stats()
        assert (st["readings"], st["malformed"], st["reordered"]) == (2, 2, 1)
        assert len(warns) == 1 and warns[0].startswith(f"wind {src.name}: malformed")
    finally:
        tx.close()
        src.close()


def test_serial_wind_lines_on_a_pty() -> None:
    """``--wind serial:...``: the odour's serial reader with the wind's line format."""
    master, slave = os.openpty()
    warns: list[str] = []
    spec = parse_wind_spec(f"serial:{os.ttyname(slave)}:115200")
    src = spec.open(warn=warns.append)
    try:
        clock = Clock()
        src.start(clock)
        clock.t_s = 2.0
        os.write(master, format_wind_line(0.25, 1.5, 7.0))
        os.write(master, b"1.0 2.0 3.0 4.0\n")  # malformed: counted, warned once
        os.write(master, b"0.5 ")  # a reading split across writes is one reading
        os.write(master, b"-1.25\r\n")
        assert src.wait_for_readings(2, WAIT_S)
        assert src.latest() == (2.0, (0.5, -1.25))
        st = src.stats()
        assert st["source"] == spec.__str__() and st["malformed"] == 1 and st["last_sensor_t_s"] == 7.0
        assert len(warns) == 1 and warns[0].startswith("wind serial:")
    finally:
        src.close()
        os.close(master)
        os.close(slave)


# ---------------------------------------------------------------- against the SITL
def _fly_cli(sitl_factory, tmp: Path, scenario: dict, mission: dict) -> tuple[int, str, dict, list, dict]:
    port = free_udp_port_number()
    sp, mp = write_files(tmp, scenario, mission)
    sitl = sitl_factory(sp, duration_s=120.0, anemometer=f"udp:127.0.0.1:{port}")
    log = tmp / "log"
    try:
        rc = main(
            ["fly", "--connect", sitl.url, "--lockstep", "--wind", f"udp:127.0.0.1:{port}"]
            + ["--mission", str(mp), "--log", str(log), "--quiet"]
        )
    finally:
        sitl.stop()
    summary = json.loads((log / "summary.json").read_text())
    rows = list(csv.DictReader(open(log / "trajectory.csv")))
    return rc, f"udp:127.0.0.1:{port}", summary, rows, sitl.truth()


# The autopilot sends no wind at all: whatever the navigator flies on is the anemometer's.
NO_AUTOPILOT_WIND = {"sensors": {"wind_source": "anemometer"}, "faults": {"wind_silent_after_s": 0.0}}


def test_fly_on_the_anemometer_alone(sitl_factory, tmp_path, capsys):
    rc, name, summary, rows, truth = _fly_cli(
        sitl_factory, tmp_path, NO_AUTOPILOT_WIND, {"max_mission_time_s": 40.0}
    )
    out = capsys.readouterr().out
    assert rc in (0, 1), out
    ws = summary["wind_source"]
    assert ws["source"] == name and ws["readings"] > 300 and ws["malformed"] == 0
    assert f"wind {name}: {ws['readings']} readings, 0 malformed" in out
    assert "wind_missing" not in summary["failsafes"]
    flying = [r for r in rows if r["phase"] not in ("", "WIND_HOLD")]
    assert len(flying) > 100 and not [r for r in rows if r["phase"] == "WIND_HOLD"]
    # The demo's wind: from the west at 1 m/s, TI 0.15, anemometer noise 0.2 m/s.
    e = [float(r["wind_e_m_s"]) for r in flying]
    n = [float(r["wind_n_m_s"]) for r in flying]
    assert sum(e) / len(e) == pytest.approx(1.0, abs=0.15) and abs(sum(n) / len(n)) < 0.15
    assert truth.final is not None and truth.final["link"]["anemometer"]["sent"] >= ws["readings"]


def test_silent_anemometer_is_the_wind_failsafe(sitl_factory, tmp_path):
    scenario = {
        **NO_AUTOPILOT_WIND,
        "sensors": {"wind_source": "anemometer", "anemometer": {"silent_after_s": 10.0}},
    }
    rc, _, summary, rows, truth = _fly_cli(sitl_factory, tmp_path, scenario, {"max_mission_time_s": 30.0})
    assert "wind_missing" in summary["failsafes"]
    held = [r for r in rows if 14.0 < float(r["t_s"]) < 29.0]
    assert held and all(r["phase"] == "WIND_HOLD" for r in held)
    still = [s for s in truth.states if 16.0 < s["t_s"] < 29.0]
    assert still and max(math.hypot(*s["vel_ned_m_s"][:2]) for s in still) < 0.1
    assert summary["outcome"] == "max_time" and truth.final["landed"] and not truth.final["failsafes"]


def test_campaign_anemometer_flight_serves_and_reads_the_anemometer(tmp_path, capsys):
    """A campaign flight with ``wind_source: anemometer`` starts the SITL with its anemometer
    port and flies the pilot on it (as ``fly --wind udp:...``); the autopilot's wind is silent."""
    from test_campaign import write_campaign

    scen = tmp_path / "s.yaml"
    sp, _ = write_files(tmp_path, {"faults": {"wind_silent_after_s": 0.0}})
    scen.write_text(sp.read_text())
    p = write_campaign(tmp_path, "  wind_source: [anemometer]\n")
    p.write_text(p.read_text().replace(f"scenario: {SCENARIO_DEMO}", f"scenario: {scen}"))
    assert f"scenario: {scen}" in p.read_text()
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), "--flights", "1", "--sitl-mode", "lockstep"]) == 0
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert len(rows) == 1 and rows[0]["error"] == "" and float(rows[0]["sim_s"]) > 20.0
    assert rows[0]["lockstep_idle_steps"] == "0"  # the SITL never ran on without the pilot
    d = out / "flights" / "f0000"
    s = json.loads((d / "summary.json").read_text())
    assert s["wind_source"]["source"].startswith("udp:127.0.0.1:") and s["wind_source"]["readings"] > 100
    assert "wind_missing" not in s["failsafes"]
    assert "wind_source: anemometer" in (d / "scenario.yaml").read_text()
