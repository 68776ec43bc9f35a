"""MAVLink FTP of both flavours, in process: list, open, read, burst read, CRC32 of the
served flight log, ArduPilot's @PARAM/param.pck decoded as MAVProxy decodes it, and the
flavour's NAK for paths outside the tree, bad sessions, a busy session slot, oversized and
garbage payloads. Never a handler error; waits are in sim time."""

from __future__ import annotations

import random
import struct

import pytest
from mission_util import InProcess
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.mavftp import MAVFTP
from sitl_util import Harness, UdpClient, pymavlink_to_sitl

from sim.sitl import ftp as F
from sim.sitl.flight_log import LOG_NAME

LOG_DIR = {"px4": "log", "ardupilot": "logs"}
FLAVOURS = ("px4", "ardupilot")


def _client(flavour: str) -> InProcess:
    h = Harness(flavour=flavour)
    h.run(1.0)
    return InProcess(h)


def _req(op: int, data: bytes = b"", seq: int = 0, session: int = 0, offset: int = 0, size=None):
    size = len(data) if size is None else size
    payload = F.HEADER.pack(seq, session, op, size, 0, 0, offset) + data
    return mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0")))


def _parse(m):
    p = bytes(m.payload)
    seq, session, op, size, req_op, burst, offset = F.HEADER.unpack_from(p)
    return {
        "seq": seq,
        "session": session,
        "op": op,
        "size": size,
        "req": req_op,
        "burst": burst,
        "offset": offset,
        "data": p[12 : 12 + size],
    }


def _ftp(c: InProcess, op: int, data: bytes = b"", **kw) -> dict:
    """One request and its answer; each request a new sequence number, as clients send them
    (ArduPilot answers a repeated one with its last reply)."""
    c.seq = kw.pop("seq", getattr(c, "seq", 0) + 2)
    c.send(_req(op, data, seq=c.seq, **kw))
    m = c.wait(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 2.0)
    assert m is not None, f"no answer to opcode {op}"
    return _parse(m)


def _nak(r: dict) -> int | None:
    return r["data"][0] if r["op"] == F.NAK else None


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_list_open_read_crc_of_the_flight_log(flavour):
    c = _client(flavour)
    root = _ftp(c, F.LIST, b"/", seq=7)
    assert root["op"] == F.ACK and root["seq"] == 8 and root["req"] == F.LIST
    # PX4 also serves its component metadata under etc/ (tests/test_sitl_component_metadata.py)
    top = "Detc\0" if flavour == "px4" else ""
    assert root["data"] == f"{top}D{LOG_DIR[flavour]}\0".encode()
    listing = _ftp(c, F.LIST, f"/{LOG_DIR[flavour]}/".encode())
    name, size = listing["data"].rstrip(b"\0").decode()[1:].split("\t")
    assert listing["data"][:1] == b"F" and name == LOG_NAME and int(size) > 0
    opened = _ftp(c, F.OPEN_RO, f"/{LOG_DIR[flavour]}/{LOG_NAME}".encode())
    assert opened["op"] == F.ACK
    (n,) = struct.unpack("<I", opened["data"])
    got = b""
    while True:
        r = _ftp(c, F.READ, session=opened["session"], offset=len(got), size=239)
        if r["op"] == F.NAK:
            assert _nak(r) == F.E_EOF
            break
        got += r["data"]
    assert len(got) == n and got.startswith(b'{"type": "event"') and b'"boot"' in got
    crc = _ftp(c, F.CRC32, f"{LOG_DIR[flavour]}/{LOG_NAME}".encode())
    assert struct.unpack("<I", crc["data"])[0] == F.crc32_raw(got)
    assert _ftp(c, F.TERMINATE, session=opened["session"])["op"] == F.ACK
    assert c.h.ap.out.counters.get("handler_errors", 0) == 0


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_burst_read_streams_the_file_then_eof(flavour):
    c = _client(flavour)
    c.h.run(20.0)  # a log longer than one packet
    opened = _ftp(c, F.OPEN_RO, f"{LOG_DIR[flavour]}/{LOG_NAME}".encode())
    (n,) = struct.unpack("<I", opened["data"])
    assert n > 2 * 239
    mark = len(c.h.rx)
    c.send(_req(F.BURST, session=opened["session"], seq=10))  # fresh: opened with seq 2
    c.h.run(0.1)
    got, seqs, last = b"", [], None
    for _, m in c.h.rx[mark:]:
        if m.get_type() == "FILE_TRANSFER_PROTOCOL":
            r = _parse(m)
            seqs.append(r["seq"])
            last = r
            if r["op"] == F.ACK:
                assert r["offset"] == len(got)
                got += r["data"]
    assert len(got) == n and seqs == list(range(11, 11 + len(seqs)))
    # PX4 ends on a NAK EOF; ArduPilot's short last packet carries burst_complete
    assert (_nak(last) == F.E_EOF) if flavour == "px4" else last["burst"] == 1


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("path", ["/../etc/passwd", "../../root", "/etc/passwd", "log/../../x", "nope"])
def test_paths_outside_the_tree_are_not_found(flavour, path):
    c = _client(flavour)
    r = _ftp(c, F.OPEN_RO, path.encode())
    if flavour == "px4":  # MavlinkFTP::_workOpen: stat() fails -> FailErrno ENOENT
        assert r["data"] == bytes([F.E_FAIL_ERRNO, F.ENOENT])
    else:  # GCS_FTP::error translates ENOENT
        assert _nak(r) == F.E_NOT_FOUND
    lst = _ftp(c, F.LIST, path.encode())
    assert _nak(lst) == (F.E_EOF if flavour == "px4" else F.E_NOT_FOUND)
    assert c.h.ap.out.counters.get("handler_errors", 0) == 0


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_bad_session_busy_slot_and_oversized(flavour):
    c = _client(flavour)
    path = f"{LOG_DIR[flavour]}/{LOG_NAME}".encode()
    read = _ftp(c, F.READ, session=3, size=10)
    assert _nak(read) == (F.E_INVALID_SESSION if flavour == "px4" else F.E_NOT_FOUND)
    assert _ftp(c, F.OPEN_RO, path)["op"] == F.ACK
    again = _ftp(c, F.OPEN_RO, path)
    assert _nak(again) == (F.E_NO_SESSIONS if flavour == "px4" else F.E_FAIL)
    assert _nak(_ftp(c, F.READ, size=240)) == F.E_INVALID_SIZE
    assert _ftp(c, F.RESET)["op"] == F.ACK
    assert _ftp(c, F.OPEN_RO, path)["op"] == F.ACK  # reset freed the slot
    write = _ftp(c, F.CREATE, b"log/x")
    assert write["data"] == bytes([F.E_FAIL_ERRNO, F.EROFS])
    unknown = _ftp(c, 99)
    assert _nak(unknown) == (F.E_UNKNOWN if flavour == "px4" else F.E_FAIL)


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_garbage_payloads_never_crash(flavour):
    c = _client(flavour)
    rng = random.Random(5)
    for _ in range(300):
        c.h.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(rng.randbytes(251))))
    c.h.run(0.5)
    assert c.h.ap.out.counters.get("handler_errors", 0) == 0
    assert c.h.ap.out.counters.get("rx_ftp", 0) == 300


def test_capability_bit_announced():
    c = _client("px4")
    c.send(
        mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0
        )
    )
    m = c.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 2.0)
    assert m.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP


def test_ardupilot_resends_its_last_reply_to_a_repeated_request():
    c = _client("ardupilot")
    first = _ftp(c, F.LIST, b"/", seq=40)
    again = _ftp(c, F.OPEN_RO, b"logs/" + LOG_NAME.encode(), seq=40)  # GCS_FTP::worker re-request
    assert again == first


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_over_udp_open_read_a_bad_path_and_a_bad_log_id(tmp_path, flavour):
    cli = UdpClient()
    try:
        cli.start("--autopilot", flavour, "--speed", "3", tmp_path=tmp_path)
        cli.connect()
        n0 = len(cli.log)

        def answer(seq: int) -> dict:
            def got() -> list:
                return [
                    r
                    for _, m in cli.log[n0:]
                    if m.get_type() == "FILE_TRANSFER_PROTOCOL" and (r := _parse(m))["seq"] == seq
                ]

            cli.wait(lambda: got(), 10.0, f"FTP reply {seq}")
            return got()[0]

        cli.send(_req(F.OPEN_RO, b"/../../etc/passwd", seq=10))
        bad = answer(11)
        assert bad["op"] == F.NAK and bad["data"][0] in (F.E_FAIL_ERRNO, F.E_NOT_FOUND)
        cli.send(_req(F.OPEN_RO, f"/{LOG_DIR[flavour]}/{LOG_NAME}".encode(), seq=20))
        opened = answer(21)
        assert opened["op"] == F.ACK
        cli.send(_req(F.READ, seq=30, session=opened["session"], size=239))
        first = answer(31)
        assert first["op"] == F.ACK and first["data"].startswith(b'{"type": "event"')
        # a log that does not exist: no LOG_DATA, and the vehicle goes on answering
        cli.send(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
        cli.send(mavlink.MAVLink_log_request_data_message(1, 1, 42, 0, 1000))
        cli.send(_req(F.TERMINATE, seq=40, session=opened["session"]))
        assert answer(41)["op"] == F.ACK
        assert not [m for _, m in cli.log[n0:] if m.get_type() == "LOG_DATA"]
    finally:
        cli.close()


def _burst_all(c: InProcess, path: bytes) -> tuple[int, bytes, dict]:
    opened = _ftp(c, F.OPEN_RO, path)
    assert opened["op"] == F.ACK, opened
    mark = len(c.h.rx)
    c.seq += 2
    c.send(_req(F.BURST, session=opened["session"], seq=c.seq))
    c.h.run(0.1)
    got, last = b"", None
    for _, m in c.h.rx[mark:]:
        if m.get_type() == "FILE_TRANSFER_PROTOCOL":
            last = _parse(m)
            if last["op"] == F.ACK:
                got += last["data"]
    _ftp(c, F.TERMINATE, session=opened["session"])
    return struct.unpack("<I", opened["data"])[0], got, last


def test_ardupilot_param_pck_decodes_as_mavproxy_reads_it():
    c = _client("ardupilot")
    params = c.h.ap.params
    size, data, last = _burst_all(c, b"@PARAM/param.pck")
    assert size == 12 * len(params)  # AP_Filesystem_Param::stat's estimate
    decoded = MAVFTP.ftp_param_decode(data)
    assert decoded is not None and decoded.defaults is None
    got = {n.decode(): v for n, v, _t in decoded.params}
    assert list(got) == params.names()
    for name in params.names():
        assert got[name] == pytest.approx(params[name], rel=1e-6, abs=1e-6)
    assert struct.unpack("<HHH", data[:6]) == (0x671B, len(params), len(params))
    # start/count select a slice; withdefaults sets the magic
    _, part, _ = _burst_all(c, b"@PARAM/param.pck?start=2&count=3&withdefaults=1")
    assert struct.unpack("<HHH", part[:6]) == (0x671C, 3, len(params))
    sliced = MAVFTP.ftp_param_decode(part)
    assert [n.decode() for n, _v, _t in sliced.params] == params.names()[2:5]
    for bad in (b"@PARAM/param.pck?start=99999", b"@PARAM/param.pck?bogus=1", b"@PARAM/param.pck?start=500"):
        r = _ftp(c, F.OPEN_RO, bad)
        assert r["data"] == bytes([F.E_FAIL_ERRNO, F.EINVAL]), bad
    assert _nak(_ftp(c, F.OPEN_RO, b"@PARAM/other.pck")) == F.E_NOT_FOUND


def test_px4_has_no_param_pck():
    c = _client("px4")
    assert _ftp(c, F.OPEN_RO, b"@PARAM/param.pck")["data"] == bytes([F.E_FAIL_ERRNO, F.ENOENT])


def test_mavproxy_ftp_client_downloads_param_pck_over_udp(tmp_path):
    """pymavlink's MAVFTP (MAVProxy's FTP client) fetches @PARAM/param.pck from the ArduPilot
    flavour at once instead of waiting out its timeout for a file that is not there."""
    with pymavlink_to_sitl("ardupilot") as (master, proc):
        data = MAVFTP(master, 1, 1).read("@PARAM/param.pck", 1 << 20)
        decoded = MAVFTP.ftp_param_decode(data)
        names = [n.decode() for n, _v, _t in decoded.params]
        assert "GUID_TIMEOUT" in names and len(names) == struct.unpack("<HHH", data[:6])[2]
    assert proc.returncode == 0
