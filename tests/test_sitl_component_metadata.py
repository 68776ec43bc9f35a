"""Component metadata as a ground station fetches it: REQUEST_MESSAGE COMPONENT_METADATA (397,
or the older COMPONENT_INFORMATION 395) -> the general metadata URI and CRC32 -> MAVLink FTP
open and read of that file -> xz -> JSON naming the parameters file -> that file read and
parsed, its parameters the SITL's own. PX4 only; ArduCopter answers FAILED. pymavlink in
process (exact sim time) and over UDP (the frames as sent, CRC extra checked against mavgen's
own parse of the messages' XML), then MAVSDK 4.x's ComponentMetadata plugin."""

from __future__ import annotations

import json
import lzma
import struct
import threading

import pytest
from mavsdk_util import mavsdk_sitl
from mission_util import InProcess
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator import mavparse
from pymavlink.generator.mavcrc import x25crc
from sitl_util import Harness, pymavlink_to_sitl

from sim.sitl import component_metadata as CM
from sim.sitl import ftp as F

GENERAL = "etc/extras/component_general.json.xz"
# The two messages as mavlink's common.xml defines them (fields in XML order).
_XML = """<?xml version="1.0"?>
<mavlink><version>3</version><messages>
<message id="395" name="COMPONENT_INFORMATION"><description>d</description>
<field type="uint32_t" name="time_boot_ms" units="ms">d</field>
<field type="uint32_t" name="general_metadata_file_crc">d</field>
<field type="char[100]" name="general_metadata_uri">d</field>
<field type="uint32_t" name="peripherals_metadata_file_crc">d</field>
<field type="char[100]" name="peripherals_metadata_uri">d</field>
</message>
<message id="397" name="COMPONENT_METADATA"><description>d</description>
<field type="uint32_t" name="time_boot_ms" units="ms">d</field>
<field type="uint32_t" name="file_crc">d</field>
<field type="char[100]" name="uri">d</field>
</message>
</messages></mavlink>
"""


def px4_crc32(data: bytes) -> int:
    """PX4's generate_crc.py crc_update from 0, written out (not the SITL's zlib shortcut)."""
    table = []
    for i in range(256):
        k = i
        for _ in range(8):
            k = (k >> 1) ^ 0xEDB88320 if k & 1 else k >> 1
        table.append(k)
    crc = 0
    for b in data:
        crc = (crc >> 8) ^ table[(crc & 0xFF) ^ b]
    return crc


def _client(flavour: str) -> InProcess:
    h = Harness(flavour=flavour)
    h.run(1.0)
    return InProcess(h)


def _request(c: InProcess, msg_id: int) -> tuple[int, list]:
    n0 = len(c.h.rx)
    res = c.h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
    return res, [m for _, m in c.h.rx[n0:]]


def _ftp_read(c: InProcess, path: str) -> bytes:
    """Open, burst-read to EOF and terminate, as MAVSDK's download does."""
    seq = [100]

    def req(op: int, data: bytes = b"", offset: int = 0) -> list:
        seq[0] += 2
        payload = F.HEADER.pack(seq[0], 0, op, len(data), 0, 0, offset) + data
        n0 = len(c.h.rx)
        c.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
        out = []
        for _, m in c.h.rx[n0:]:
            if m.get_type() == "FILE_TRANSFER_PROTOCOL":
                p = bytes(m.payload)
                s, _sess, op_, size, _r, burst, off = F.HEADER.unpack_from(p)
                out.append((op_, off, p[12 : 12 + size], burst))
        return out

    ((op, _o, data, _b),) = req(F.OPEN_RO, path.encode())
    assert op == F.ACK, f"open {path}: NAK {data!r}"
    (size,) = struct.unpack("<I", data)
    got = bytearray()
    while len(got) < size:
        replies = req(F.BURST, offset=len(got))
        for op, off, chunk, _burst in replies:
            if op == F.ACK:
                assert off == len(got)
                got += chunk
    assert req(F.TERMINATE)[0][0] == F.ACK
    return bytes(got)


def _check_files(c: InProcess, uri: bytes, file_crc: int) -> dict:
    """Follow the general URI to the parameters JSON; every CRC as PX4's build computes it."""
    assert uri == b"mftp://" + GENERAL.encode()
    general = lzma.decompress(_ftp_read(c, uri.decode()[len("mftp://") :]))
    assert px4_crc32(general) == file_crc  # generate_crc.py: over the uncompressed file
    doc = json.loads(general)
    assert doc["version"] == 1
    (ptype,) = doc["metadataTypes"]  # only what the SITL serves: no web fallback
    assert set(ptype) == {"type", "uri", "fileCrc"} and ptype["type"] == CM.COMP_METADATA_TYPE_PARAMETER
    assert ptype["uri"].startswith("mftp://")
    params_xz = _ftp_read(c, ptype["uri"][len("mftp://") :])
    assert px4_crc32(params_xz) == ptype["fileCrc"]  # generate_component_general.py: of the .xz
    return json.loads(lzma.decompress(params_xz))


def _check_parameters(doc: dict, params) -> None:
    assert doc["version"] == 1
    names = [p["name"] for p in doc["parameters"]]
    assert names == params.names()  # the SITL's PARAM list, in its order
    for p in doc["parameters"]:
        name = p["name"]
        real = params.mav_type(name) == mavlink.MAV_PARAM_TYPE_REAL32
        assert p["type"] == ("Float" if real else "Int32")
        assert p["default"] == params[name] and isinstance(p["default"], float if real else int)
        assert (p["min"], p["max"]) == params.limits(name)
    by = {p["name"]: p for p in doc["parameters"]}
    assert by["MPC_XY_VEL_MAX"]["units"] == "m/s" and by["MPC_XY_VEL_MAX"]["shortDesc"]
    assert by["COM_OF_LOSS_T"]["units"] == "s"


@pytest.mark.parametrize("msg_id", [CM.MSG_ID_COMPONENT_METADATA, CM.MSG_ID_COMPONENT_INFORMATION])
def test_px4_metadata_to_the_parameters_file_in_process(msg_id):
    c = _client("px4")
    res, sent = _request(c, msg_id)
    assert res == mavlink.MAV_RESULT_ACCEPTED
    name = "COMPONENT_METADATA" if msg_id == CM.MSG_ID_COMPONENT_METADATA else "COMPONENT_INFORMATION"
    assert [m.get_type() for m in sent] == [name, "COMMAND_ACK"]  # the message, then the ack
    m = sent[0]
    assert m.time_boot_ms == c.h.ap.time_boot_ms
    if msg_id == CM.MSG_ID_COMPONENT_METADATA:
        uri, crc = m.uri, m.file_crc
    else:
        uri, crc = m.general_metadata_uri, m.general_metadata_file_crc
        assert m.peripherals_metadata_uri == b"" and m.peripherals_metadata_file_crc == 0
    _check_parameters(_check_files(c, uri, crc), c.h.ap.params)


def test_px4_metadata_is_static_from_boot():
    """A parameter set later changes its value, not the metadata's default (nor the CRC)."""
    c = _client("px4")
    _r, (m0, _a) = _request(c, CM.MSG_ID_COMPONENT_METADATA)
    boot = c.h.ap.params["MPC_XY_VEL_MAX"]
    c.send(c.cli.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", boot + 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert c.h.ap.params["MPC_XY_VEL_MAX"] == boot + 1.0
    _r, (m1, _a) = _request(c, CM.MSG_ID_COMPONENT_METADATA)
    assert m1.file_crc == m0.file_crc
    doc = _check_files(c, m1.uri, m1.file_crc)
    assert {p["name"]: p for p in doc["parameters"]}["MPC_XY_VEL_MAX"]["default"] == boot


@pytest.mark.parametrize("msg_id", [CM.MSG_ID_COMPONENT_METADATA, CM.MSG_ID_COMPONENT_INFORMATION])
def test_arducopter_answers_failed_and_serves_no_metadata(msg_id):
    c = _client("ardupilot")
    res, sent = _request(c, msg_id)
    assert res == mavlink.MAV_RESULT_FAILED  # GCS_Common.cpp: no ap_message -> MSG_LAST
    assert [m.get_type() for m in sent] == ["COMMAND_ACK"]
    n0 = len(c.h.rx)
    payload = F.HEADER.pack(3, 0, F.OPEN_RO, len(GENERAL), 0, 0, 0) + GENERAL.encode()
    c.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    (nak,) = [bytes(m.payload) for _, m in c.h.rx[n0:] if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert nak[3] == F.NAK and nak[12] == F.E_NOT_FOUND


@pytest.mark.parametrize(
    "path",
    [
        "etc/extras/actuators.json.xz",  # a metadata type the SITL does not list
        "etc/extras/../../../etc/passwd",
        "/etc/extras/../extras/../../log/../../x",
        "etc/extras/parameters.json",  # only the .xz is served
    ],
)
def test_px4_bad_paths_are_answered_not_found(path):
    c = _client("px4")
    n0 = len(c.h.rx)
    payload = F.HEADER.pack(3, 0, F.OPEN_RO, len(path), 0, 0, 0) + path.encode()
    c.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    (reply,) = [bytes(m.payload) for _, m in c.h.rx[n0:] if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert reply[3] == F.NAK and reply[12:14] == bytes([F.E_FAIL_ERRNO, F.ENOENT])
    # Writing there is refused as anywhere in the read-only tree.
    n0 = len(c.h.rx)
    payload = F.HEADER.pack(5, 0, F.CREATE, len(GENERAL), 0, 0, 0) + GENERAL.encode()
    c.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    (reply,) = [bytes(m.payload) for _, m in c.h.rx[n0:] if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert reply[12:14] == bytes([F.E_FAIL_ERRNO, F.EROFS])
    assert c.h.ap.out.counters.get("handler_errors", 0) == 0


def test_px4_odd_requests_are_answered_as_px4_answers_them():
    """request_message ignores param2..7 (a metadata type asked for there, NaN included): the
    general URI all the same; COMMAND_INT too; another system's request is not ours."""
    c = _client("px4")
    h = c.h
    for p2 in (CM.COMP_METADATA_TYPE_PARAMETER, 99.0, float("nan"), -1e30):
        n0 = len(h.rx)
        assert h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 397, p2, 1e9) == mavlink.MAV_RESULT_ACCEPTED
        (m,) = [m for _, m in h.rx[n0:] if m.get_type() == "COMPONENT_METADATA"]
        assert m.uri == b"mftp://" + GENERAL.encode()
    n0 = len(h.rx)
    h.send(h.cli.command_int_encode(1, 1, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 397, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for _, m in h.rx[n0:]] == ["COMPONENT_METADATA", "COMMAND_ACK"]
    n0 = len(h.rx)
    assert h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 397, target=7) is None
    assert [m for _, m in h.rx[n0:]] == []
    assert h.ap.out.counters.get("handler_errors", 0) == 0


def test_the_crc_extras_are_mavgens(tmp_path):
    xml_path = tmp_path / "metadata.xml"
    xml_path.write_text(_XML)
    xml = mavparse.MAVXML(str(xml_path), wire_protocol_version=mavparse.PROTOCOL_2_0)
    extras = {m.name: m.crc_extra for m in xml.message}
    assert CM.ComponentMetadataMessage.crc_extra == extras["COMPONENT_METADATA"]
    assert CM.ComponentInformationMessage.crc_extra == extras["COMPONENT_INFORMATION"]
    wire = {m.name: [f.name for f in m.ordered_fields] for m in xml.message}
    assert CM.ComponentMetadataMessage.fieldnames == wire["COMPONENT_METADATA"]
    assert CM.ComponentInformationMessage.fieldnames == wire["COMPONENT_INFORMATION"]


def _frame_payload(frame: bytes, crc_extra: int) -> bytes:
    """The payload of a MAVLink 2 frame, after checking its CRC with ``crc_extra``."""
    n = frame[1]
    crc = x25crc(frame[1 : 10 + n])
    crc.accumulate([crc_extra])
    assert struct.unpack("<H", frame[10 + n : 12 + n])[0] == crc.crc
    return frame[10 : 10 + n]


def _udp_ftp_read(master, path: str) -> bytes:
    """Open and read ``path`` over the wire, one request and one answer at a time (pymavlink's
    MAVFTP drops PX4's answers: PX4 addresses them to component 0, MAVFTP wants its own)."""
    seq = [0]

    def req(op: int, data: bytes = b"", offset: int = 0, size: int | None = None) -> tuple[int, bytes]:
        seq[0] += 1
        n = len(data) if size is None else size
        payload = F.HEADER.pack(seq[0], 0, op, n, 0, 0, offset) + data
        master.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        while True:
            m = master.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=5)
            assert m is not None, f"no FTP answer to opcode {op}"
            p = bytes(m.payload)
            s, _sess, op_, size_, _r, _b, _off = F.HEADER.unpack_from(p)
            if s == (seq[0] + 1) & 0xFFFF:
                return op_, p[12 : 12 + size_]

    op, data = req(F.OPEN_RO, path.encode())
    assert op == F.ACK, f"open {path}: NAK {data!r}"
    (size,) = struct.unpack("<I", data)
    got = b""
    while len(got) < size:
        op, data = req(F.READ, offset=len(got), size=F.MAX_DATA)
        assert op == F.ACK
        got += data
    assert req(F.TERMINATE)[0] == F.ACK
    return got


def test_px4_over_udp_with_pymavlink(tmp_path):
    """The whole chain over loopback: pymavlink's REQUEST_MESSAGE, the 397 frame as sent
    (unknown to pymavlink's dialect: decoded and CRC-checked here), the files over FTP."""
    with pymavlink_to_sitl("px4") as (master, proc):
        master.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 397, 0, 0, 0, 0, 0, 0)
        m = master.recv_match(type="UNKNOWN_397", blocking=True, timeout=10)
        assert m is not None, "no COMPONENT_METADATA"
        extra = CM.ComponentMetadataMessage.crc_extra
        got = CM.ComponentMetadataMessage.unpack(_frame_payload(bytes(m.data), extra))
        assert got.uri == b"mftp://" + GENERAL.encode()
        general = lzma.decompress(_udp_ftp_read(master, GENERAL))
        assert px4_crc32(general) == got.file_crc
        (ptype,) = json.loads(general)["metadataTypes"]
        params_xz = _udp_ftp_read(master, ptype["uri"][len("mftp://") :])
        assert px4_crc32(params_xz) == ptype["fileCrc"]
        doc = json.loads(lzma.decompress(params_xz))
        names = {p["name"] for p in doc["parameters"]}
        assert {"MPC_XY_VEL_MAX", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "NAV_ACC_RAD"} <= names
    assert proc.returncode == 0


def test_mavsdk_component_metadata_plugin_gets_the_parameters(tmp_path, monkeypatch):
    """MAVSDK 4.x: request the autopilot's metadata, download it over MAVLink FTP (burst) and
    parse it; the parameters JSON is the SITL's list. HOME points at tmp_path so MAVSDK's
    metadata cache (~/.cache/mavsdk) starts empty: every run downloads."""
    from mavsdk.plugins.component_metadata import (
        ComponentMetadata,
        ComponentMetadataError,
        ComponentMetadataResult,
        MetadataType,
    )
    from mavsdk.plugins.param import Param

    monkeypatch.setenv("HOME", str(tmp_path))
    done = threading.Event()
    updates: list = []

    def on_update(u, _ud=None) -> None:
        updates.append(u)
        if u.type == MetadataType.ALL_COMPLETED:
            done.set()

    with mavsdk_sitl(tmp_path, "--autopilot", "px4", "--speed", "2") as system:
        meta = ComponentMetadata(system)
        meta.subscribe_metadata_available(on_update)
        meta.request_autopilot_component()
        assert done.wait(60.0), f"metadata not completed; updates {updates}"
        doc = json.loads(meta.get_metadata(1, MetadataType.PARAMETER).json_metadata)
        with pytest.raises(ComponentMetadataError) as e:
            meta.get_metadata(1, MetadataType.EVENTS)  # not listed in the general file
        assert e.value.result == ComponentMetadataResult.NOT_AVAILABLE
        listed = {p.name for p in Param(system).get_all_params().float_params} | {
            p.name for p in Param(system).get_all_params().int_params
        }
    assert [u.type for u in updates if u.type != MetadataType.ALL_COMPLETED] == [MetadataType.PARAMETER]
    assert {p["name"] for p in doc["parameters"]} == listed
    # Both files went through MAVSDK's download, xz inflation and cache (keyed by their CRCs).
    cached = sorted(
        p.name.split("_type-")[1] for p in (tmp_path / ".cache/mavsdk/component_metadata").glob("*.cache")
    )
    assert cached == ["00_trans-0.cache", "01_trans-0.cache"]
