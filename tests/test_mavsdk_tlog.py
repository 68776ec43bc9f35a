"""The MAVSDK backend's flight tlog: libmavsdk on a ``raw://`` connection, the backend on the
socket (plume_pilot/vehicle/mavsdk/raw_link.py), every valid frame received and every frame
sent in the pymavlink backend's tlog format. Against the free-running bundled SITL on a free
loopback port; waits are on vehicle time with timeouts."""

from __future__ import annotations

import io
import os
import socket
import struct
import time
from collections import Counter

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from plume_pilot.demo import DEMO_SCENARIO  # noqa: E402
from plume_pilot.vehicle.base import LogWriteFailed  # noqa: E402
from sim.sitl.process import SitlProcess, read_truth  # noqa: E402

pytest.importorskip("mavsdk")
from plume_pilot.vehicle.mavsdk import MavsdkVehicle  # noqa: E402


def _sitl(tmp, autopilot: str) -> SitlProcess:
    return SitlProcess(
        DEMO_SCENARIO,
        url="udpin:127.0.0.1:0",
        port_file=tmp / "sitl.port",
        speed=2.0,
        autopilot=autopilot,
        truth=tmp / "truth.jsonl",
        log=tmp / "sitl.log",
        duration_s=120.0,
    )


def _read_tlog(path) -> list[tuple[float, object]]:
    """(UNIX s, message) of every record, as mavlogdump reads a tlog."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        out.append((m._timestamp, m))
    return out


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_backend_writes_both_directions_to_the_tlog(tmp_path, autopilot):
    tlog = tmp_path / "flight.tlog"
    w0 = time.time()
    with _sitl(tmp_path, autopilot) as proc:
        port = proc.wait_port(30)
        v = MavsdkVehicle(
            f"udpout:127.0.0.1:{port}", tlog=tlog, log_path=tmp_path / "mavsdk.log", log_echo=None
        )
        try:
            v.connect(timeout_s=30)
            t0 = v.telemetry().t_s
            v.wait_until(t0 + 3.0, timeout_s=10.0)
            tel = v.telemetry()
            assert tel.t_s >= t0 + 3.0 - 1e-6 and tel.position_ned_m is not None
        finally:
            v.close()
        proc.stop()
    w1 = time.time()
    recs = _read_tlog(tlog)
    assert recs, "empty tlog"
    stamps = [t for t, _ in recs]
    assert w0 - 1 <= stamps[0] and stamps[-1] <= w1 + 1
    assert all(b >= a - 1e-3 for a, b in zip(stamps, stamps[1:], strict=False))  # written in order
    by_src = Counter((m.get_srcSystem(), m.get_srcComponent(), m.get_type()) for _, m in recs)
    # Received: the autopilot's heartbeat and position; sent: MAVSDK's heartbeat (1:195).
    assert by_src[(1, 1, "HEARTBEAT")] >= 3 and by_src[(1, 1, "LOCAL_POSITION_NED")] > 10
    assert by_src[(1, 195, "HEARTBEAT")] >= 3
    raw = v.link
    assert raw is not None
    assert raw.counters["rx_frames"] + raw.counters["tx_frames"] == len(recs)
    assert raw.counters["rx_bad_frames"] == 0
    # What the SITL received (its only client: MAVSDK) is what the tlog says was sent.
    _, _, final = read_truth(tmp_path / "truth.jsonl")
    sent = sum(n for (s, c, _), n in by_src.items() if (s, c) == (1, 195))
    assert final["link"]["rx_frames"] == sent == raw.counters["tx_frames"]
    assert v.telemetry() is not None  # no LogWriteFailed: the log never failed


class _FailingFile(io.RawIOBase):
    """A binary file that takes ``limit`` bytes, then fails as a full disk does."""

    def __init__(self, limit: int) -> None:
        self.limit, self.n = limit, 0
        self.name = "full.tlog"

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        if self.n + len(b) > self.limit:
            raise OSError(28, "No space left on device")
        self.n += len(b)
        return len(b)


def test_a_tlog_that_fails_is_reported_once_and_reception_goes_on(tmp_path):
    f = _FailingFile(limit=2000)
    with _sitl(tmp_path, "px4") as proc:
        port = proc.wait_port(30)
        v = MavsdkVehicle(f"udpout:127.0.0.1:{port}", tlog=f, log_path=tmp_path / "mavsdk.log", log_echo=None)
        try:
            with pytest.raises(LogWriteFailed, match="full.tlog: No space left on device"):
                v.connect(timeout_s=30)
                v.wait_until(v.telemetry().t_s + 1.0, timeout_s=10.0)
                v.telemetry()
            t1 = v.telemetry().t_s  # reported once; reception goes on
            assert t1 is not None
            assert v.wait_until(t1 + 1.0, timeout_s=10.0).t_s >= t1 + 1.0 - 1e-6
        finally:
            v.close()
        proc.stop()
    assert f.n <= 2000 and v.link is not None and v.link.counters["rx_frames"] > 0


def test_the_tlog_record_format_is_the_pymavlink_backends(tmp_path):
    # 8-byte big-endian UNIX microseconds, then the frame: the first record parses by hand.
    tlog = tmp_path / "flight.tlog"
    with _sitl(tmp_path, "px4") as proc:
        port = proc.wait_port(30)
        v = MavsdkVehicle(
            f"udpout:127.0.0.1:{port}", tlog=tlog, log_path=tmp_path / "mavsdk.log", log_echo=None
        )
        try:
            v.connect(timeout_s=30)
        finally:
            v.close()
        proc.stop()
    data = tlog.read_bytes()
    (usec,) = struct.unpack(">Q", data[:8])
    assert abs(usec / 1e6 - time.time()) < 600
    assert data[8] == 0xFD  # a MAVLink 2 frame follows
    length = data[9]
    assert len(data) >= 8 + 10 + length + 2


def test_a_listening_link_with_a_tlog(tmp_path):
    # fly's other form: the pilot listens (udpin), the autopilot sends to it.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tlog = tmp_path / "flight.tlog"
    v = MavsdkVehicle(f"udpin:127.0.0.1:{port}", tlog=tlog, log_path=tmp_path / "mavsdk.log", log_echo=None)
    with SitlProcess(DEMO_SCENARIO, port, speed=2.0, autopilot="px4", duration_s=60.0):
        try:
            v.connect(timeout_s=30)
            t0 = v.telemetry().t_s
            assert v.wait_until(t0 + 1.0, timeout_s=10.0).t_s >= t0 + 1.0 - 1e-6
        finally:
            v.close()
    types = Counter((m.get_srcComponent(), m.get_type()) for _, m in _read_tlog(tlog))
    assert types[(1, "HEARTBEAT")] >= 1 and types[(195, "HEARTBEAT")] >= 1
