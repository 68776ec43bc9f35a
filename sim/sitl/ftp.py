"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) over a small read-only virtual tree, answered as PX4
(``MavlinkFTP``) and ArduPilot (``GCS_FTP``) answer it. Sans-I/O: ``handle(msg)`` takes one
decoded FILE_TRANSFER_PROTOCOL message; replies (a burst read's whole stream included) go
to the shared ``Outputs``. Each rule is cited in CONTRACT.md.

The tree maps normalized paths (``"log/flight.jsonl"``) to byte providers, read when a file
is opened (its size then stays fixed for the session, as a real open file's stat does).
Anything not in the tree, ``..`` included, is not found: no path ever leaves the tree.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.modes import PX4
from sim.sitl.outputs import COMPID, SYSID, Outputs
from sim.sitl.param_pack import parse_query

# Opcodes (MAVLink FTP; PX4 mavlink_ftp.h Opcode, ArduPilot GCS_FTP.h FTP_OP).
NONE, TERMINATE, RESET, LIST, OPEN_RO, READ = 0, 1, 2, 3, 4, 5
CREATE, WRITE, REMOVE_FILE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME = 6, 7, 8, 9, 10, 11, 12, 13
CRC32, BURST = 14, 15
ACK, NAK = 128, 129
WRITE_OPS = (CREATE, WRITE, REMOVE_FILE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME)
# NAK codes (data[0]).
E_FAIL, E_FAIL_ERRNO, E_INVALID_SIZE, E_INVALID_SESSION, E_NO_SESSIONS = 1, 2, 3, 4, 5
E_EOF, E_UNKNOWN, E_EXISTS, E_PROTECTED, E_NOT_FOUND = 6, 7, 8, 9, 10
# errno values (Linux/NuttX) a NAK FailErrno carries in data[1].
ENOENT, EBADF, EISDIR, EINVAL, EROFS = 2, 9, 21, 22, 30
PARAM_PCK = "@PARAM/param.pck"
PARAM_STAT_BYTES = 12  # AP_Filesystem_Param::stat: the size estimate per parameter

HEADER = struct.Struct("<HBBBBBxI")  # seq, session, opcode, size, req_opcode, burst_complete, offset
MAX_DATA = 239  # 251-byte payload minus the 12-byte header
PX4_BURST_CHUNK = 35000  # PX4 MavlinkFTP::send: bytes per burst before burst_complete
APM_BURST_PACKETS = 2000  # ArduPilot GCS_FTP BurstReadFile transfer_size
APM_SESSION_TIMEOUT_MS = 3000  # ArduPilot FTP_SESSION_TIMEOUT: an idle open file is reclaimed


@dataclass
class _Req:
    seq: int
    session: int
    opcode: int
    size: int
    offset: int
    data: bytes  # the whole 239-byte data area

    @property
    def text(self) -> str:
        """The path argument: ``size`` bytes, cut at the first NUL (both autopilots do)."""
        raw = self.data[: min(self.size, MAX_DATA - 1)]
        return raw.split(b"\0", 1)[0].decode("latin-1")


@dataclass
class _Session:
    content: bytes
    client: tuple[int, int]
    session: int
    last_ms: int


def normalize(path: str) -> str | None:
    """Tree key of ``path`` (leading/trailing ``/`` and ``.`` parts dropped); None when it
    would climb out (``..``)."""
    parts = [p for p in path.split("/") if p not in ("", ".")]
    if ".." in parts:
        return None
    return "/".join(parts)


def crc32_raw(data: bytes) -> int:
    """CRC-32 (0xEDB88320 table) from 0 without final inversion: PX4 ``crc32part`` and
    ArduPilot ``crc_crc32`` as the FTP CalcFileCRC32 answers use them."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


class Ftp:
    """FTP server of one flavour over ``files`` (tree key -> bytes provider)."""

    msg_ids = frozenset({mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL})

    def __init__(
        self,
        flavour: str,
        out: Outputs,
        files: dict[str, Callable[[], bytes]],
        now_ms,
        param_pack: Callable[[dict[str, int]], tuple[bytes | None, int]] | None = None,
    ) -> None:
        self.px4 = flavour == PX4
        self.param_pack = param_pack  # ArduPilot's @PARAM/param.pck, built per open
        self._open_size = 0  # the size the last open reports
        self.out = out
        self.mav = out.mav
        self.files = files
        self.now_ms = now_ms
        self.sess: _Session | None = None
        self.last_size = 0  # PX4 keeps the last session's file size for a session-less burst
        self._last_reply: tuple[tuple[tuple[int, int], int, int], bytes] | None = None  # ArduPilot re-request

    # ------------------------------------------------------------------ tree
    def _dirs(self) -> set[str]:
        dirs = {""}
        for key in self.files:
            parts = key.split("/")
            dirs.update("/".join(parts[:i]) for i in range(1, len(parts)))
        return dirs

    def _entries(self, d: str) -> list[str]:
        """Entries of directory ``d``, as the list answer spells them (sorted by name)."""
        prefix = d + "/" if d else ""
        names: dict[str, str] = {}
        for key in self.files:
            if key.startswith(prefix):
                rest = key[len(prefix) :]
                name = rest.split("/", 1)[0]
                if "/" in rest:
                    names[name] = f"D{name}"
                else:
                    names[name] = f"F{name}\t{len(self.files[key]())}"
        return [names[n] for n in sorted(names)]

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg) -> None:
        out = self.out
        if msg.target_system != SYSID or (not self.px4 and msg.target_component not in (0, COMPID)):
            out.count("rx_other_target")
            return
        payload = bytes(msg.payload) if not isinstance(msg.payload, bytes) else msg.payload
        payload = payload.ljust(HEADER.size + MAX_DATA, b"\0")
        seq, session, opcode, size, _req, _burst, offset = HEADER.unpack_from(payload)
        req = _Req(seq, session, opcode, size, offset, payload[HEADER.size :])
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        out.count("rx_ftp")
        if opcode in (ACK, NAK):
            return  # ArduPilot eats them; PX4 would NAK UnknownCommand to a stray reply
        if not self.px4 and self._last_reply is not None:
            key, frame = self._last_reply
            if key == (client, session, (seq + 1) & 0xFFFF):
                self._send(client, frame)  # ArduPilot resends its last reply to a re-request
                return
        if size > MAX_DATA:
            self._reply(client, req, nak=E_INVALID_SIZE)
            return
        if self.px4:
            self._px4(client, req)
        else:
            self._apm(client, req)

    # ------------------------------------------------------------------ PX4
    def _px4(self, client, req: _Req) -> None:
        op = req.opcode
        s = self.sess
        if op == NONE:
            self._reply(client, req)
        elif op == TERMINATE:
            if req.session != 0 or s is None:
                self._reply(client, req, nak=E_INVALID_SESSION)
            else:
                self.sess = None
                self._reply(client, req)
        elif op == RESET:
            self.sess = None
            self._reply(client, req)
        elif op == LIST:
            d = normalize(req.text)
            if d is None or d not in self._dirs():
                # MavlinkFTP::_workList: a directory that cannot be opened ends the list (EOF)
                self.out.statustext(
                    mavlink.MAV_SEVERITY_CRITICAL, "FTP: can't open path (file system corrupted?)"
                )
                self._reply(client, req, nak=E_EOF)
                return
            self._list(client, req, self._entries(d), eof_past_end=req.offset != 0)
        elif op == OPEN_RO:
            if s is not None:
                self._reply(client, req, nak=E_NO_SESSIONS)
                return
            content = self._open(client, req)
            if content is not None:
                self.sess = _Session(content, client, 0, self.now_ms())
                self.last_size = len(content)
                self._reply(client, req, data=struct.pack("<I", len(content)), session=0)
        elif op == READ:
            if req.session != 0 or s is None:
                self._reply(client, req, nak=E_INVALID_SESSION)
            elif req.offset >= len(s.content):
                self._reply(client, req, nak=E_EOF)
            else:
                self._reply(client, req, data=s.content[req.offset : req.offset + MAX_DATA])
        elif op == BURST:
            if req.session != 0 and s is None:
                self._reply(client, req, nak=E_INVALID_SESSION)
            else:
                self._px4_burst(client, req, s)
        elif op == CRC32:
            content = self._open(client, req)
            if content is not None:
                self._reply(client, req, data=struct.pack("<I", crc32_raw(content)))
        elif op in WRITE_OPS:
            self._reply(client, req, nak=E_FAIL_ERRNO, errno=EROFS)  # the tree is read-only
        else:
            self._reply(client, req, nak=E_UNKNOWN)

    def _px4_burst(self, client, req: _Req, s: _Session | None) -> None:
        """MavlinkFTP::send: data ACKs from the offset until EOF (a NAK EOF) or 35000 bytes
        (the last ACK then carries burst_complete)."""
        seq = req.seq + 1
        offset = req.offset
        sent = 0
        while True:
            size = len(s.content) if s is not None else self.last_size
            if offset >= size:
                self._reply(client, req, nak=E_EOF, seq=seq, offset=offset)
                return
            if s is None:
                self._reply(client, req, nak=E_FAIL_ERRNO, errno=EBADF, seq=seq, offset=offset)
                return
            chunk = s.content[offset : offset + MAX_DATA]
            sent += len(chunk)
            done = sent > PX4_BURST_CHUNK
            self._reply(client, req, data=chunk, seq=seq, offset=offset, burst_complete=done)
            offset += len(chunk)
            seq += 1
            if done:
                return

    # ------------------------------------------------------------------ ArduPilot
    def _apm(self, client, req: _Req) -> None:
        op = req.opcode
        now = self.now_ms()
        s = self.sess
        if op == RESET:
            if s is not None and s.client == client:
                self.sess = None
            self._reply(client, req)
            return
        mine = s is not None and s.client == client and s.session == req.session
        if not mine and s is not None and now - s.last_ms < APM_SESSION_TIMEOUT_MS:
            self._reply(client, req, nak=E_NO_SESSIONS)  # the one slot is busy
            return
        if not mine:
            s = self.sess = None  # claim the slot (closing an idle one)
        if op == NONE:
            self._reply(client, req)
        elif op == TERMINATE:
            self.sess = None
            self._reply(client, req)
        elif op == LIST:
            self._apm_list(client, req)
        elif op == OPEN_RO:
            self._apm_open(client, req, s, now)
        elif op in (READ, BURST):
            if s is None:
                self._reply(client, req, nak=E_NOT_FOUND)
                return
            s.last_ms = now
            if op == READ:
                chunk = s.content[req.offset : req.offset + min(MAX_DATA, req.size)]
                if not chunk:
                    self._reply(client, req, nak=E_EOF)
                else:
                    self._reply(client, req, data=chunk)
                return
            self._apm_burst(client, req, s)
        elif op == CRC32:
            if not self._name_ok(req):
                self._reply(client, req, nak=E_INVALID_SIZE)
                return
            content = self._open(client, req)
            if content is not None:
                self._reply(client, req, data=struct.pack("<I", crc32_raw(content)))
        elif op in WRITE_OPS:
            self._reply(client, req, nak=E_FAIL_ERRNO, errno=EROFS)
        else:
            self._reply(client, req, nak=E_FAIL)  # GCS_FTP: unsupported opcode -> Fail

    def _apm_list(self, client, req: _Req) -> None:
        """GCS_FTP ListDirectory: a directory that is not there is NAK FileNotFound; an
        offset past its entries, NAK EOF."""
        if not self._name_ok(req):
            self._reply(client, req, nak=E_INVALID_SIZE)
            return
        d = normalize(req.text)
        if d is None or d not in self._dirs():
            self._reply(client, req, nak=E_NOT_FOUND)  # FailErrno with ENOENT, translated
            return
        entries = self._entries(d)
        if req.offset >= len(entries):
            self._reply(client, req, nak=E_EOF)
            return
        self._list(client, req, entries, eof_past_end=True)

    def _apm_open(self, client, req: _Req, s: _Session | None, now: int) -> None:
        """GCS_FTP OpenFileRO: the one session slot taken by the file (NAK Fail while the
        client's own session holds a file)."""
        if s is not None:
            self._reply(client, req, nak=E_FAIL)
            return
        if not self._name_ok(req):
            self._reply(client, req, nak=E_INVALID_SIZE)
            return
        content = self._open(client, req)
        if content is not None:
            self.sess = _Session(content, client, req.session, now)
            self._reply(client, req, data=struct.pack("<I", self._open_size))

    def _apm_burst(self, client, req: _Req, s: _Session) -> None:
        """GCS_FTP BurstReadFile: up to 2000 packets of ``size`` bytes (0: 239); a short
        packet carries burst_complete, and reading at the end answers NAK EOF."""
        step = req.size if req.size else MAX_DATA
        seq = req.seq + 1
        for i in range(APM_BURST_PACKETS):
            offset = req.offset + i * step
            chunk = s.content[offset : offset + step]
            if not chunk:
                self._reply(client, req, nak=E_EOF, seq=seq, offset=offset)
                return
            done = len(chunk) < step or i == APM_BURST_PACKETS - 1
            self._reply(client, req, data=chunk, seq=seq, offset=offset, burst_complete=done)
            seq += 1
            if len(chunk) < step:
                return

    @staticmethod
    def _name_ok(req: _Req) -> bool:
        """GCS_FTP::Session::check_name_len: a non-empty name of ``size`` bytes (or one NUL more)."""
        if req.size == 0:
            return False
        n = req.data[:MAX_DATA].find(b"\0")
        n = MAX_DATA if n < 0 else n
        return n == req.size or (req.size - n == 1)

    # ------------------------------------------------------------------ shared
    def _open(self, client, req: _Req) -> bytes | None:
        """Content of the file named in ``req``, or None after NAKing as the flavour does."""
        key = normalize(req.text)
        if key is not None and self.param_pack is not None and key.split("?", 1)[0] == PARAM_PCK:
            parsed = parse_query(key)
            content, n_params = (None, 0) if parsed is None else self.param_pack(parsed[1])
            if content is None:  # AP_Filesystem_Param::open / read: EINVAL
                self._reply(client, req, nak=E_FAIL_ERRNO, errno=EINVAL)
                return None
            self._open_size = PARAM_STAT_BYTES * n_params  # stat's estimate; the reads end at EOF
            return content
        if key is not None and key in self.files:
            content = self.files[key]()
            self._open_size = len(content)
            return content
        if key is not None and key in self._dirs():
            self._reply(client, req, nak=E_FAIL_ERRNO, errno=EISDIR)
        elif self.px4:
            self._reply(client, req, nak=E_FAIL_ERRNO, errno=ENOENT)  # stat() fails
        else:
            self._reply(client, req, nak=E_NOT_FOUND)
        return None

    def _list(self, client, req: _Req, entries: list[str], eof_past_end: bool) -> None:
        data = b""
        for e in entries[req.offset :]:
            b = e.encode("latin-1") + b"\0"
            if len(data) + len(b) > MAX_DATA:
                break
            data += b
        if not data and eof_past_end:
            self._reply(client, req, nak=E_EOF)
        else:
            self._reply(client, req, data=data)

    def _reply(
        self,
        client: tuple[int, int],
        req: _Req,
        data: bytes = b"",
        nak: int = 0,
        errno: int = 0,
        seq: int | None = None,
        offset: int | None = None,
        session: int | None = None,
        burst_complete: bool = False,
    ) -> None:
        if nak:
            data = bytes([nak, errno]) if nak == E_FAIL_ERRNO else bytes([nak])
            self.out.count(f"ftp_nak_{nak}")
        header = HEADER.pack(
            (req.seq + 1 if seq is None else seq) & 0xFFFF,
            req.session if session is None else session,
            NAK if nak else ACK,
            len(data),
            req.opcode,
            1 if burst_complete else 0,
            req.offset if offset is None else offset,
        )
        frame = (header + data).ljust(HEADER.size + MAX_DATA, b"\0")
        if not self.px4:
            self._last_reply = ((client, req.session, (req.seq + 1) & 0xFFFF), frame)
        self._send(client, frame)

    def _send(self, client: tuple[int, int], frame: bytes) -> None:
        comp = 0 if self.px4 else client[1]  # PX4 _reply zeroes target_component
        self.out.send(self.mav.file_transfer_protocol_encode(0, client[0], comp, list(frame)))
