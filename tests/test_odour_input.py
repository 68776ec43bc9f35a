"""Odour from a companion-computer sensor (``plume-pilot fly --odour``): the line and datagram
formats, the serial reader on a pty, the UDP reader on loopback, malformed input, staleness,
the CLI's parse errors, and flights on the fake vehicle whose odour comes only from UDP.

Senders and readers stay in step by waiting on the source's reading count (with a
timeout), never by sleeping; the fake vehicle's clock only moves in ``wait_until``."""

from __future__ import annotations

import json
import math
import os
import socket
from pathlib import Path

import pytest
from toy_plume import ConePlume

from plume_pilot.cli import main
from plume_pilot.flight import fly_mission
from plume_pilot.mission import MissionRunner, mission_from_dict
from plume_pilot.sensors import (
    MalformedReading,
    OdourSpec,
    OdourVehicle,
    Reading,
    SerialOdourSource,
    UdpOdourSource,
    parse_datagram,
    parse_line,
    parse_odour_spec,
)
from plume_pilot.vehicle import LogWriteFailed
from plume_pilot.vehicle.fake import FakeVehicle

WIND = (-1.0, 0.0)  # air moving south: the plume trails south of the source
WAIT_S = 5.0  # wall timeout for a reading to cross the loopback / pty


def wind_const(t, ned):
    return WIND


# ---------------------------------------------------------------- formats
@pytest.mark.parametrize(
    "raw, want",
    [
        (b"1.5", Reading(1.5)),
        (b"  -0.25\r", Reading(-0.25)),
        (b"12.5 3e-2", Reading(0.03, 12.5)),
        (b"12.5,3", Reading(3.0, 12.5)),
        (b"12.5\t3", Reading(3.0, 12.5)),
        (b"", None),
        (b"\r", None),
    ],
)
def test_line_format(raw: bytes, want: Reading | None) -> None:
    assert parse_line(raw) == want


@pytest.mark.parametrize(
    "raw", [b"abc", b"1 2 3", b"nan", b"inf", b"1e999", b"1_000", b"0x10", b"\xff1.0", b"1" * 300]
)
def test_malformed_lines(raw: bytes) -> None:
    with pytest.raises(MalformedReading):
        parse_line(raw)


@pytest.mark.parametrize(
    "raw, want",
    [
        (b'{"value": 1.23}', Reading(1.23)),
        (b'{"value": 2, "t_s": 10.5, "unit": "ppm"}', Reading(2.0, 10.5)),
        (b'{"value": 2, "t_s": null}', Reading(2.0)),
    ],
)
def test_datagram_format(raw: bytes, want: Reading) -> None:
    assert parse_datagram(raw) == want


@pytest.mark.parametrize(
    "raw",
    [
        b"1.23",
        b"[1.23]",
        b'{"v": 1}',
        b'{"value": "1.2"}',
        b'{"value": true}',
        b'{"value": NaN}',
        b'{"value": 1, "t_s": "now"}',
        b"\xff\xfe",
        b"{",
        json.dumps({"value": 1, "pad": "x" * 2000}).encode(),
    ],
)
def test_malformed_datagrams(raw: bytes) -> None:
    with pytest.raises(MalformedReading):
        parse_datagram(raw)


@pytest.mark.parametrize(
    "text, want",
    [
        ("mavlink", OdourSpec("mavlink")),
        ("MAVLINK", OdourSpec("mavlink")),
        ("serial:/dev/ttyUSB0:115200", OdourSpec("serial", path="/dev/ttyUSB0", baud=115200)),
        ("serial:/dev/ttyACM1:9600", OdourSpec("serial", path="/dev/ttyACM1", baud=9600)),
        ("serial:/dev/ttyUSB0", OdourSpec("serial", path="/dev/ttyUSB0", baud=115200)),
        ("serial:///dev/ttyUSB0:57600", OdourSpec("serial", path="/dev/ttyUSB0", baud=57600)),
        ("udp:0.0.0.0:14600", OdourSpec("udp", host="0.0.0.0", port=14600)),
        ("udp://127.0.0.1:9", OdourSpec("udp", host="127.0.0.1", port=9)),
    ],
)
def test_spec_forms(text: str, want: OdourSpec) -> None:
    assert parse_odour_spec(text) == want
    # The canonical form parses back to the same spec (it is what messages show).
    assert parse_odour_spec(str(want)) == want


@pytest.mark.parametrize(
    "text",
    [
        "",
        "bogus",
        "mavlink:x",
        "serial",
        "serial:",
        "serial::115200",
        "serial:/dev/ttyUSB0:0",
        "udp",
        "udp:14600",
        "udp::14600",
        "udp:0.0.0.0:0",
        "udp:0.0.0.0:70000",
        "udp:0.0.0.0:port",
        "tcp:127.0.0.1:5000",
    ],
)
def test_bad_specs_name_the_parameter(text: str) -> None:
    with pytest.raises(ValueError, match=r"^odour: .*" + repr(text).replace("[", r"\[")):
        parse_odour_spec(text)


# ---------------------------------------------------------------- the CLI
@pytest.mark.parametrize("text", ["bogus", "udp:0.0.0.0:0", "serial:"])
def test_cli_bad_odour_is_exit_2_naming_it(text: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        main(["fly", "--odour", text])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--odour" in err and repr(text) in err


def test_cli_odour_device_that_cannot_open_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    missing = tmp_path / "no-such-tty"
    rc = main(["fly", "--odour", f"serial:{missing}:9600", "--log", str(tmp_path / "log"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--odour serial:{missing}:9600" in err and "cannot open" in err


def test_cli_odour_port_taken_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        rc = main(["fly", "--odour", f"udp:127.0.0.1:{port}", "--log", str(tmp_path), "--quiet"])
    assert rc == 2
    assert f"--odour udp:127.0.0.1:{port}: cannot open" in capsys.readouterr().err


def test_cli_wraps_the_vehicle_and_releases_the_sensor(tmp_path: Path) -> None:
    """No autopilot answers (connect times out, exit 3): the UDP sensor's port was bound by
    the flight and is free again afterwards."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        odour_port = s.getsockname()[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        mav_port = s.getsockname()[1]
    args = ["fly", "--odour", f"udp:127.0.0.1:{odour_port}", "--connect", f"udpin:127.0.0.1:{mav_port}"]
    rc = main([*args, "--timeout", "0.2", "--log", str(tmp_path), "--quiet"])
    assert rc == 3
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", odour_port))  # would raise EADDRINUSE had the source leaked


# ---------------------------------------------------------------- the readers
class Clock:
    """A vehicle clock the test sets."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


@pytest.fixture
def pty_source():
    master, slave = os.openpty()
    warnings: list[str] = []
    src = SerialOdourSource(os.ttyname(slave), 115200, warn=warnings.append)
    yield src, master, warnings
    src.close()
    os.close(master)
    os.close(slave)


def test_serial_lines_on_a_pty(pty_source) -> None:
    src, master, warnings = pty_source
    os.write(master, b"9.9\n")  # before start: no vehicle time for it, discarded
    clock = Clock()
    # The flush sees what the pty holds: wait until the line is there.
    assert src._serial.in_waiting or _poll(lambda: src._serial.in_waiting)
    src.start(clock)
    assert src.stats()["discarded_at_start"] == 4
    clock.t_s = 3.0
    os.write(master, b"1.5\n")
    os.write(master, b"2.")  # a reading split across writes is one reading
    os.write(master, b"5\r\n")
    assert src.wait_for_readings(2, WAIT_S)
    assert src.latest() == (3.0, 2.5)
    clock.t_s = 3.5
    os.write(master, b"10.0 0.75\n")
    assert src.wait_for_readings(3, WAIT_S)
    assert src.latest() == (3.5, 0.75)
    assert src.peak_since(2.9) == 2.5 and src.peak_since(3.0) == 2.5 and src.peak_since(3.1) == 0.75
    assert src.stats()["last_sensor_t_s"] == 10.0
    assert src.stats()["malformed"] == 0 and warnings == []


def test_serial_line_cut_by_the_start_is_skipped(pty_source) -> None:
    src, master, warnings = pty_source
    os.write(master, b"9.9\n12")  # the sensor is mid-line when the flight starts
    assert _poll(lambda: src._serial.in_waiting == 6)
    src.start(Clock())
    os.write(master, b"3.4\n1.0\n")
    assert src.wait_for_readings(1, WAIT_S)
    assert src.latest()[1] == 1.0  # not "123.4", not the stale 9.9
    assert src.stats()["malformed"] == 0 and warnings == []


def test_serial_device_gone_warns_once_and_goes_silent() -> None:
    master, slave = os.openpty()
    warnings: list[str] = []
    src = SerialOdourSource(os.ttyname(slave), 115200, warn=warnings.append)
    try:
        src.start(Clock())
        os.close(slave)
        os.close(master)  # the USB adapter unplugged: reads fail
        assert _poll(lambda: warnings, n=500)
        assert len(warnings) == 1 and "read failed" in warnings[0]
        assert _poll(lambda: not src._thread.is_alive())
        assert src.latest() is None
    finally:
        src.close()


def _poll(cond, n: int = 200) -> bool:
    """``cond()`` becoming true while the pty delivers (select with a timeout, no sleep)."""
    import select

    for _ in range(n):
        if cond():
            return True
        select.select([], [], [], 0.01)
    return bool(cond())


def test_serial_malformed_lines_are_counted_and_warned_once(pty_source) -> None:
    src, master, warnings = pty_source
    clock = Clock()
    src.start(clock)
    os.write(master, b"1.0\nhello\n1 2 3\n" + b"7" * 400 + b"\n\n2.0\n")
    # Lines are taken in order: once 2.0 is in, everything before it was judged.
    assert src.wait_for_readings(2, WAIT_S)
    st = src.stats()
    assert st["readings"] == 2 and st["malformed"] == 3
    assert src.latest()[1] == 2.0 and src.peak_since(-1.0) == 2.0
    assert len(warnings) == 1 and "malformed" in warnings[0] and "serial:" in warnings[0]


@pytest.fixture
def udp_source():
    warnings: list[str] = []
    src = UdpOdourSource("127.0.0.1", 0, warn=warnings.append)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield src, (lambda b: tx.sendto(b, src.address)), warnings
    tx.close()
    src.close()


def test_udp_datagrams_on_loopback(udp_source) -> None:
    src, send, warnings = udp_source
    send(b'{"value": 9.9}')
    send(b'{"value": 9.9}')
    clock = Clock()
    src.start(clock)
    assert src.stats()["discarded_at_start"] == 2
    assert src.latest() is None
    clock.t_s = 1.0
    send(b'{"value": 0.5, "t_s": 100.0}')
    clock_then = 1.0
    assert src.wait_for_readings(1, WAIT_S)
    clock.t_s = 1.2
    send(b"not json")
    send(b'{"value": 4.0, "t_s": 99.5}')  # sent after t_s 100: reordered, dropped
    send(b'{"value": "x"}')
    send(b'{"value": 3.0, "t_s": 100.1}')
    assert src.wait_for_readings(2, WAIT_S)
    st = src.stats()
    assert (st["readings"], st["malformed"], st["reordered"]) == (2, 2, 1)
    assert st["last_sensor_t_s"] == 100.1
    assert src.latest() == (1.2, 3.0)
    assert src.peak_since(clock_then - 0.1) == 3.0 and src.peak_since(1.2) == 3.0
    assert src.peak_since(1.25) is None
    assert len(warnings) == 1 and "udp:127.0.0.1:" in warnings[0]
    # A sensor restart (its clock far behind) is accepted, not taken for reordering.
    send(b'{"value": 1.0, "t_s": 0.2}')
    assert src.wait_for_readings(3, WAIT_S)
    assert src.stats()["last_sensor_t_s"] == 0.2


def test_udp_close_stops_the_reader(udp_source) -> None:
    src, _send, _ = udp_source
    src.start(Clock())
    src.close()
    assert not src._thread.is_alive()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(src.address)  # the port is free again


# ---------------------------------------------------------------- the vehicle wrapper
def _udp_vehicle(odour_fn=lambda t, ned: 5.0, **kw) -> tuple[OdourVehicle, FakeVehicle, socket.socket]:
    """A fake vehicle whose own (MAVLink-style) odour is a strong 5.0, wrapped with a UDP
    source: only what arrives over UDP may count."""
    fake = FakeVehicle(odour_fn, wind_const, **kw)
    v = OdourVehicle(fake, UdpOdourSource("127.0.0.1", 0, warn=lambda s: None))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return v, fake, tx


def test_wrapper_replaces_odour_and_goes_stale() -> None:
    v, fake, tx = _udp_vehicle()
    with v, tx:
        v.connect()
        tel = v.wait_until(2.0, 1.0)
        assert fake.telemetry().odour == 5.0  # the autopilot's odour, ignored
        assert tel.odour is None and tel.odour_age_s is None and v.odour_peak_since(0.0) is None
        tx.sendto(b'{"value": 0.8}', v.source.address)
        assert v.source.wait_for_readings(1, WAIT_S)
        tel = v.telemetry()
        assert (tel.odour, tel.odour_age_s) == (0.8, 0.0)
        # Stamped with the vehicle time last received (2.0): a step whose snapshot said 2.0
        # must not miss it.
        assert v.odour_peak_since(2.0) == 0.8 and v.odour_peak_since(2.05) is None
        tel = v.wait_until(2.6, 1.0)
        assert tel.odour == 0.8 and math.isclose(tel.odour_age_s, 0.6, abs_tol=1e-6)
        # Everything else is the backend's.
        assert tel.position_ned_m == fake.telemetry().position_ned_m and v.autopilot is fake.autopilot
        assert v.dt_s == fake.dt_s  # backend extras reach through
        tel = v.wait_until(3.5, 1.0)
        assert tel.odour_age_s > 1.0  # past sensor.stale_s (1 s): the runner's stale failsafe
        assert v.odour_stats()["readings"] == 1


def test_wrapper_vehicle_clock_going_back_forgets_readings() -> None:
    v, fake, tx = _udp_vehicle()
    with v, tx:
        v.connect()
        v.wait_until(5.0, 1.0)
        tx.sendto(b'{"value": 0.8}', v.source.address)
        assert v.source.wait_for_readings(1, WAIT_S)
        fake.t_s = fake.last_seen_t = 0.5  # the autopilot rebooted
        tel = v.telemetry()
        assert tel.odour is None and v.odour_peak_since(0.0) is None


class _FailingOnce(FakeVehicle):
    """telemetry() raises a log failure once when armed to (as MavlinkVehicle does)."""

    fail = False

    def telemetry(self):
        if self.fail:
            self.fail = False
            raise LogWriteFailed("flight log: disk full (test)")
        return super().telemetry()


def test_a_backend_failure_met_by_the_reader_reaches_the_runner() -> None:
    fake = _FailingOnce(lambda t, ned: None, wind_const)
    v = OdourVehicle(fake, UdpOdourSource("127.0.0.1", 0, warn=lambda s: None))
    with v, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        v.connect()
        v.wait_until(1.0, 1.0)
        fake.fail = True
        tx.sendto(b'{"value": 0.8}', v.source.address)
        assert v.source.wait_for_readings(1, WAIT_S)
        assert not fake.fail  # the reader's stamp met it
        with pytest.raises(LogWriteFailed):
            v.telemetry()
        tel = v.telemetry()  # once only, as from the backend
        assert tel.odour == 0.8 and tel.odour_age_s == 0.0  # stamped with the last known time


# ---------------------------------------------------------------- flights
class UdpSensor:
    """The fake vehicle's odour function that sends each physics step's reading over UDP
    instead (JSON, with the sensor's time) and returns None: the vehicle itself has none.
    It waits for the reading to be taken, so the flight stays in lockstep."""

    def __init__(self, plume, until_s: float = math.inf) -> None:
        self.plume, self.until_s = plume, until_s
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.source: UdpOdourSource | None = None
        self.sent = 0

    def __call__(self, t, ned):
        if self.source is None or t > self.until_s:
            return None
        c = self.plume(t, ned)
        self.tx.sendto(json.dumps({"value": c, "t_s": t}).encode(), self.source.address)
        self.sent += 1
        if not self.source.wait_for_readings(self.sent, WAIT_S):
            raise AssertionError(f"reading {self.sent} not received in {WAIT_S}s")
        return None


MISSION = {
    "sensor": {"threshold": 0.0635},
    "strategy": {"navigator": {"ground_speed_m_s": 1.0}},
    "arrival": {"odour_level": 3.0},
    "max_mission_time_s": 120,
}


def test_flight_finds_the_source_on_udp_odour_alone(tmp_path: Path) -> None:
    sensor = UdpSensor(ConePlume())
    fake = FakeVehicle(sensor, wind_const, start_ned_m=(0.0, 0.5, 0.0))
    sensor.source = UdpOdourSource("127.0.0.1", 0, warn=lambda s: None)
    v = OdourVehicle(fake, sensor.source)
    with sensor.tx:
        res = fly_mission(mission_from_dict(MISSION, "udp"), v, tmp_path, quiet=True)
    assert fake.odour is None and fake.odour_hist == []  # nothing came through the autopilot
    assert res.outcome.outcome == "arrived" and res.outcome.exit_code == 0, res.outcome.reason
    assert res.summary["times_s"]["first_detection"] is not None
    est = res.summary["source_estimate"]["ned_m"]
    assert math.hypot(est[0] - 20.0, est[1]) < 3.0
    st = v.odour_stats()
    assert st["readings"] == sensor.sent > 100 and st["malformed"] == 0
    assert not sensor.source._thread.is_alive()  # closed with the vehicle
    # The log's odour column is the UDP sensor's.
    rows = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert any(float(r.split(",")[rows[0].split(",").index("odour")]) > 0.0635 for r in rows[1:])


def test_udp_sensor_going_silent_is_the_stale_failsafe() -> None:
    sensor = UdpSensor(ConePlume(), until_s=6.0)
    fake = FakeVehicle(sensor, wind_const, start_ned_m=(0.0, 0.5, 0.0))
    sensor.source = UdpOdourSource("127.0.0.1", 0, warn=lambda s: None)
    v = OdourVehicle(fake, sensor.source)
    m = mission_from_dict(
        {**MISSION, "max_mission_time_s": 30, "plume_lost": {"after_s": 5, "action": "hold"}}, "silent"
    )
    events, samples = [], []
    r = MissionRunner(m, v, on_sample=samples.append, on_event=lambda t, s: events.append((t, s)))
    with sensor.tx, v:
        v.connect()
        out = r.run()
    assert any(s.detected for s in samples if s.t_s <= 6.0)  # the sensor was heard
    warns = [e for e in events if "odour readings stale" in e[1]]
    assert len(warns) == 1 and warns[0][0] > 6.0 + 1.0 - 0.15  # after sensor.stale_s of silence
    after = [s for s in samples if s.t_s > 7.5 and s.phase == "SEARCH"]
    assert after and not any(s.detected for s in after)
    assert out.outcome == "plume_lost" and out.action == "hold"


def test_cli_fly_with_udp_odour_end_to_end(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """``plume-pilot fly --odour udp:...`` on the fake vehicle (standing in for the MAVLink
    backend): the CLI wraps it, the flight arrives on UDP odour alone, the source's counts
    are printed and the malformed datagram is warned about once."""
    import plume_pilot.sensors as sensors
    import plume_pilot.vehicle.mavlink as mavlink

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sensor = UdpSensor(ConePlume())
    fake = FakeVehicle(sensor, wind_const, start_ned_m=(0.0, 0.5, 0.0))
    garbage_sent = []

    class Recorded(OdourVehicle):
        def connect(self, timeout_s: float = 10.0) -> None:
            super().connect(timeout_s)
            sensor.source = self.source
            sensor.tx.sendto(b"\x00garbage", self.source.address)
            garbage_sent.append(True)

    monkeypatch.setattr(mavlink, "MavlinkVehicle", lambda url, **kw: fake)
    monkeypatch.setattr(sensors, "OdourVehicle", Recorded)
    mission = tmp_path / "m.yaml"
    mission.write_text(json.dumps({"name": "udp", **MISSION}))
    with sensor.tx:
        rc = main(
            ["fly", "--odour", f"udp:127.0.0.1:{port}", "--mission", str(mission)]
            + ["--log", str(tmp_path / "log"), "--quiet"]
        )
    out, err = capsys.readouterr()
    assert garbage_sent and rc == 0, (out, err)
    assert fake.odour is None  # nothing came through the "autopilot"
    assert f"odour udp:127.0.0.1:{port}: {sensor.sent} readings, 1 malformed" in out
    assert err.count("malformed") == 1
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["outcome"] == "arrived"
    assert summary["odour_source"]["readings"] == sensor.sent and summary["odour_source"]["malformed"] == 1
