"""Component metadata (COMPONENT_METADATA 397, the older COMPONENT_INFORMATION 395) and the
metadata files served over MAVLink FTP, as PX4 answers a ground station's
ComponentInformationManager (QGroundControl) or ComponentMetadata plugin (MAVSDK); ArduPilot
answers neither. Sources and deviations: sim/sitl/CONTRACT.md "Component metadata".

PX4 (``streams/COMPONENT_METADATA.hpp`` / ``COMPONENT_INFORMATION.hpp``
``request_message``): the message names the general metadata file
``mftp://etc/extras/component_general.json.xz`` and carries the CRC32 that
``src/lib/component_information/generate_crc.py`` computes over the *uncompressed*
``component_general.json``; that file (``generate_component_general.py``) lists the other
metadata types, each with its URI and the CRC32 of the file the URI names (the ``.xz``).
Here the general file lists the parameters only (``mftp://etc/extras/parameters.json.xz``),
built from the SITL's own parameter table at boot as PX4's ``px4params/jsonout.py`` writes
``parameters.json``. No ``uriFallback`` (PX4 points at a web server): a client of the SITL
never leaves loopback.

pymavlink 2.4.50's dialects do not define messages 395 and 397, so both are declared here
(fields from mavlink ``common.xml``; the CRC extra computed from them as mavgen does).
"""

from __future__ import annotations

import json
import lzma
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

from sim.sitl.ftp import crc32_raw
from sim.sitl.modes import PX4
from sim.sitl.outputs import Outputs, SimClock
from sim.sitl.params import MAV_PARAM_TYPE_REAL32, ParamTable

MSG_ID_COMPONENT_INFORMATION = 395
MSG_ID_COMPONENT_METADATA = 397
COMP_METADATA_TYPE_GENERAL, COMP_METADATA_TYPE_PARAMETER = 0, 1
URI_LEN = 100
EXTRAS_DIR = "etc/extras"
GENERAL_FILE = f"{EXTRAS_DIR}/component_general.json.xz"
PARAMETERS_FILE = f"{EXTRAS_DIR}/parameters.json.xz"
GENERAL_URI = f"mftp://{GENERAL_FILE}"
PARAMETERS_URI = f"mftp://{PARAMETERS_FILE}"
XZ_PRESET = 9  # generate_component_general.py save_compressed: lzma.open(..., preset=9)

ACCEPTED, FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED


def message_crc_extra(name: str, fields: list[tuple[str, str, int]]) -> int:
    """MAVLink's CRC extra of a message (pymavlink ``mavparse.message_checksum``) from its
    fields ``(type, name, array_length)`` in wire order (largest type first)."""
    crc = x25crc()
    crc.accumulate_str(name + " ")
    for ftype, fname, n in fields:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if n:
            crc.accumulate([n])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


class _UriMessage(mavlink.MAVLink_message):
    """A message of uint32 fields then char[100] URIs (the two metadata messages)."""

    id = 0
    msgname = ""
    fieldnames: list[str] = []
    n_u32 = 0
    crc_extra = 0
    unpacker = struct.Struct("<")

    def __init__(self, *values: Any) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        for k, v in zip(self.fieldnames, values, strict=True):
            setattr(self, k, v)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        vals = [getattr(self, k) for k in self.fieldnames]
        return self._pack(mav, self.crc_extra, self.unpacker.pack(*vals), force_mavlink1=force_mavlink1)

    @classmethod
    def unpack(cls, payload: bytes) -> _UriMessage:
        """Decode a payload (MAVLink 2 drops trailing zeros: padded back here)."""
        vals = list(cls.unpacker.unpack(bytes(payload).ljust(cls.unpacker.size, b"\0")))
        for i in range(cls.n_u32, len(vals)):
            vals[i] = vals[i].split(b"\0", 1)[0]
        return cls(*vals)


class ComponentMetadataMessage(_UriMessage):
    id = MSG_ID_COMPONENT_METADATA
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    n_u32 = 2
    crc_extra = message_crc_extra(
        msgname, [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", URI_LEN)]
    )
    unpacker = struct.Struct("<II100s")


class ComponentInformationMessage(_UriMessage):
    id = MSG_ID_COMPONENT_INFORMATION
    msgname = "COMPONENT_INFORMATION"
    # Wire order: the uint32 fields first, then the char arrays (the XML interleaves them).
    fieldnames = [
        "time_boot_ms",
        "general_metadata_file_crc",
        "peripherals_metadata_file_crc",
        "general_metadata_uri",
        "peripherals_metadata_uri",
    ]
    n_u32 = 3
    crc_extra = message_crc_extra(
        msgname,
        [
            ("uint32_t", "time_boot_ms", 0),
            ("uint32_t", "general_metadata_file_crc", 0),
            ("uint32_t", "peripherals_metadata_file_crc", 0),
            ("char", "general_metadata_uri", URI_LEN),
            ("char", "peripherals_metadata_uri", URI_LEN),
        ],
    )
    unpacker = struct.Struct("<III100s100s")


# Units and short descriptions of the parameters the SITL's models read (PX4's own units;
# the descriptions say what the parameter does here). Others get neither, as PX4's JSON
# leaves out a field its source does not give.
_PX4_DOCS: dict[str, tuple[str, str]] = {
    "MIS_TAKEOFF_ALT": ("m", "Take-off altitude above home"),
    "COM_OF_LOSS_T": ("s", "Offboard setpoint timeout before the loss action (Hold)"),
    "COM_DISARM_PRFLT": ("s", "Disarm after this long armed on the ground without take-off"),
    "COM_DISARM_LAND": ("s", "Disarm after this long landed"),
    "MPC_XY_VEL_MAX": ("m/s", "Maximum horizontal velocity"),
    "MPC_Z_VEL_MAX_UP": ("m/s", "Maximum ascent velocity"),
    "MPC_Z_VEL_MAX_DN": ("m/s", "Maximum descent velocity"),
    "MPC_ACC_HOR": ("m/s^2", "Horizontal acceleration limit"),
    "MPC_TKO_SPEED": ("m/s", "Take-off climb rate"),
    "MPC_LAND_SPEED": ("m/s", "Landing descent rate"),
    "RTL_RETURN_ALT": ("m", "Return altitude above home"),
    "MPC_YAWRAUTO_MAX": ("deg/s", "Maximum yaw rate in auto modes"),
    "NAV_ACC_RAD": ("m", "Mission waypoint acceptance radius"),
    "NAV_MC_ALT_RAD": ("m", "Mission waypoint altitude acceptance radius"),
    "GF_ACTION": ("", "Geofence breach action"),
    "COM_RC_LOSS_T": ("s", "Manual control loss timeout"),
    "COM_FAIL_ACT_T": ("s", "Delay before a failsafe action"),
    "MPC_VEL_MANUAL": ("m/s", "Maximum horizontal velocity under manual control"),
    "MPC_MAN_Y_MAX": ("deg/s", "Maximum yaw rate under manual control"),
    "MPC_XY_CRUISE": ("m/s", "Default horizontal mission speed"),
    "FLW_TGT_HT": ("m", "Follow-target height"),
    "FLW_TGT_DST": ("m", "Follow-target distance"),
    "FLW_TGT_FA": ("deg", "Follow-target angle"),
    "FLW_TGT_MAX_VEL": ("m/s", "Follow-target maximum velocity"),
    "MPC_TILTMAX_AIR": ("deg", "Maximum tilt in the air"),
    "MPC_THR_HOVER": ("norm", "Hover thrust"),
}


def parameters_json(params: ParamTable) -> bytes:
    """PX4's ``parameters.json`` for ``params`` as they are now (their defaults at boot):
    ``jsonout.py`` fields, ``json.dumps(..., sort_keys=True)``."""
    out = []
    for name in params.names():
        real = params.mav_type(name) == MAV_PARAM_TYPE_REAL32
        lo, hi = params.limits(name)

        def typed(v: float, real: bool = real) -> float | int:
            return float(v) if real else int(v)

        p: dict[str, Any] = {
            "name": name,
            "type": "Float" if real else "Int32",
            "default": typed(params[name]),
            "min": typed(lo),
            "max": typed(hi),
            "group": name.split("_", 1)[0],
            "category": "Standard",
        }
        units, short = _PX4_DOCS.get(name, ("", ""))
        if units:
            p["units"] = units
        if short:
            p["shortDesc"] = short
        out.append(p)
    return json.dumps({"version": 1, "parameters": out}, sort_keys=True).encode()


def general_json(parameters_xz: bytes) -> bytes:
    """``component_general.json`` naming the parameters file with the CRC32 of its ``.xz``
    (``generate_component_general.py`` reads the compressed metadata file)."""
    crc = crc32_raw(parameters_xz)
    types = [{"type": COMP_METADATA_TYPE_PARAMETER, "uri": PARAMETERS_URI, "fileCrc": crc}]
    return json.dumps({"version": 1, "metadataTypes": types}).encode()


class ComponentMetadata:
    """REQUEST_MESSAGE of 395/397 and the files they point to (PX4 only)."""

    msg_ids = frozenset({MSG_ID_COMPONENT_INFORMATION, MSG_ID_COMPONENT_METADATA})

    def __init__(self, flavour: str, params: ParamTable, clock: SimClock, out: Outputs) -> None:
        self.px4 = flavour == PX4
        self.clock = clock
        self.out = out
        self.files: dict[str, Callable[[], bytes]] = {}
        if self.px4:
            params_xz = lzma.compress(parameters_json(params), preset=XZ_PRESET)
            general = general_json(params_xz)
            self.general_crc = crc32_raw(general)  # generate_crc.py: over the uncompressed file
            general_xz = lzma.compress(general, preset=XZ_PRESET)
            self.files = {GENERAL_FILE: lambda: general_xz, PARAMETERS_FILE: lambda: params_xz}

    def request(self, msg_id: int) -> int:
        """Answer REQUEST_MESSAGE for ``msg_id`` (one of ``msg_ids``); the command result."""
        if not self.px4:
            # GCS_MAVLINK::handle_command_request_message: no ap_message for either id
            # (mavlink_id_to_ap_message_id gives MSG_LAST) -> MAV_RESULT_FAILED, nothing sent.
            self.out.count("rx_metadata_unsupported")
            return FAILED
        uri = GENERAL_URI.encode()
        t_ms = self.clock.time_boot_ms & 0xFFFFFFFF
        if msg_id == MSG_ID_COMPONENT_METADATA:
            m: _UriMessage = ComponentMetadataMessage(t_ms, self.general_crc, uri)
        else:
            m = ComponentInformationMessage(t_ms, self.general_crc, 0, uri, b"")
        self.out.send(m)
        return ACCEPTED
