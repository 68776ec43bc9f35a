"""The MAVSDK backend's own link, for the flight's ``.tlog``: libmavsdk on a ``raw://``
connection, this module on the socket.

MAVSDK 4.x shows no raw frames on its own connections (MavlinkDirect gives JSON fields,
re-encoded they would not be the frames on the wire). On ``raw://`` it takes received bytes
(``Mavsdk.pass_received_raw_bytes``) and hands over every frame it sends
(``Mavsdk.subscribe_raw_bytes_to_be_sent``), so the socket is ours: pymavlink's connection
for the same URL the pymavlink backend opens. Every valid frame received and every frame
sent is written to the tlog in the pymavlink backend's format (``link.Tlog``: 8-byte
big-endian UNIX microseconds, then the frame), then passed on.

In lockstep (``lockstep=True``, for ``plume-pilot sitl --lockstep``) the link is the gate
between the SITL and libmavsdk, so that the SITL waits for the pilot:

* received frames are only queued (an :class:`~plume_pilot.vehicle.mavlink.lockstep.Inbox`
  of ``(frame, message)``); the caller's thread :meth:`release` s them one by one, in order,
  to libmavsdk and the tlog (a frame still held at close was never seen and is not logged);
* what leaves is packed again in one sequence (what is dropped leaves no gap);
* libmavsdk's own TIMESYNC frames never reach the SITL (it answers a request at once from
  its own clock, which would let the SITL run ahead of what the pilot consumed); the
  backend answers with :meth:`send_timesync` when it has applied the request;
* libmavsdk's offboard setpoints reach the SITL only when the backend asked for one
  (:meth:`expect_setpoint`, the value it set): its re-send at 20 Hz of wall time is
  dropped, so each setpoint leaves at a vehicle time the backend chose;
* the requests libmavsdk sends (COMMAND_LONG / COMMAND_INT, PARAM_SET / PARAM_REQUEST_READ, SET_MODE) are
  tracked until their answer is released (COMMAND_ACK, PARAM_VALUE), so a command's
  caller knows whether libmavsdk still waits for the SITL (:attr:`awaiting`).
"""

from __future__ import annotations

import os
import select
import struct
import threading
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from plume_common.mavlink_frames import parse_frames  # noqa: E402
from plume_pilot.vehicle.base import ConnectTimeout  # noqa: E402
from plume_pilot.vehicle.mavlink.clock import HostClock  # noqa: E402
from plume_pilot.vehicle.mavlink.link import Tlog, TlogHolder  # noqa: E402
from plume_pilot.vehicle.mavlink.lockstep import Inbox  # noqa: E402

RAW_URL = "raw://"  # libmavsdk's connection for bytes its caller moves
_POLL_S = 0.1  # how soon the receiver sees close()
_SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"
_REQUESTS = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "PARAM_REQUEST_READ", "SET_MODE")


class RawLink(TlogHolder):
    """The socket of ``url`` (pymavlink's form) between libmavsdk and the autopilot, with
    the tlog of both directions. Counters: ``rx_datagrams``, ``rx_frames`` (valid, logged),
    ``rx_bad_frames``, ``tx_frames``, ``tx_errors``; in lockstep also
    ``tx_timesync_dropped`` (libmavsdk's own), ``tx_setpoint_resends_dropped``,
    ``tx_request_retries`` (a request sent again while unanswered: libmavsdk's wall-time
    retry) and ``tx_timesync_answers`` (ours). ``tlog`` None: no tlog."""

    def __init__(
        self, url: str, host: HostClock, tlog: str | Path | BinaryIO | None, *, lockstep: bool = False
    ) -> None:
        self.url = url
        self.host = host
        self.lockstep = lockstep
        self.inbox = Inbox(host)  # lockstep: (frame, message) received, not yet released
        self._tlog_target = tlog
        self._tlog: Tlog | None = None
        self.conn: Any = None  # pymavlink's connection (untyped)
        self._sdk: Any = None
        self._mav = mavlink.MAVLink(None)  # only to cut and check received frames
        self._mav.robust_parsing = True
        self._lock = threading.Lock()  # the tlog and the socket's writes
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self.counters = {
            "rx_datagrams": 0,
            "rx_frames": 0,
            "rx_bad_frames": 0,
            "tx_frames": 0,
            "tx_errors": 0,
            "tx_timesync_dropped": 0,
            "tx_setpoint_resends_dropped": 0,
            "tx_request_retries": 0,
            "tx_timesync_answers": 0,
        }
        # Lockstep: the setpoint the backend asked for and not yet seen leave (its
        # velocity and yaw as float32, as on the wire), and the requests not yet answered.
        self.tx_cond = threading.Condition(self._lock)
        self._expected: tuple[float, ...] | None = None
        self.awaiting: dict[tuple[str, int], int] = {}
        self.requests_sent = 0
        self._ts_mav = mavlink.MAVLink(None)

    def open(self) -> None:
        """Open the socket and the tlog (before libmavsdk gets its ``raw://`` connection)."""
        try:
            self.conn = mavutil.mavlink_connection(self.url, dialect="ardupilotmega")
        except Exception as e:  # socket errors, bad device
            raise ConnectTimeout(f"cannot open {self.url}: {e}") from None
        if self._tlog_target is not None:
            self._tlog = Tlog(self._tlog_target, self.host)

    def set_source(self, system: int, component: int) -> None:
        """The identity our own frames (TIMESYNC answers) carry: libmavsdk's."""
        self._ts_mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)

    def start(self, sdk: Any) -> None:
        """Wire libmavsdk in: its frames out through the socket, the socket's into it."""
        self._sdk = sdk
        sdk.subscribe_raw_bytes_to_be_sent(self._on_tx)
        self._thread = threading.Thread(target=self._rx_loop, name="mavsdk-raw-rx", daemon=True)
        self._thread.start()

    def _on_tx(self, data: bytes) -> None:
        """libmavsdk's thread: one or more whole frames to send."""
        with self._lock:
            msgs, _ = parse_frames(mavlink.MAVLink(None), data)
            if self.lockstep:
                msgs = [m for m in msgs if self._lockstep_pass(m)]
                if not msgs:
                    return
                data = b"".join(self._resequence(m) for m in msgs)
            for m in msgs:
                if self._tlog is not None:
                    self._tlog.write(bytes(m.get_msgbuf()))
                self.counters["tx_frames"] += 1
            self._write(data)

    def _lockstep_pass(self, m: Any) -> bool:
        """Lockstep (under the lock): whether one of libmavsdk's frames may leave."""
        typ = m.get_type()
        if typ == "TIMESYNC":
            self.counters["tx_timesync_dropped"] += 1
            return False
        if typ == _SETPOINT:
            v = _setpoint_key(m.vx, m.vy, m.vz, m.yaw)
            if self._expected is None or not _same(v, self._expected):
                self.counters["tx_setpoint_resends_dropped"] += 1
                return False
            self._expected = None
            self.tx_cond.notify_all()
            return True
        if typ in _REQUESTS:
            key = (typ, int(getattr(m, "command", getattr(m, "custom_mode", 0))))
            if typ.startswith("PARAM_"):
                key = ("PARAM", 0)
            if key in self.awaiting:
                self.counters["tx_request_retries"] += 1
            self.awaiting[key] = self.awaiting.get(key, 0) + 1
            self.requests_sent += 1
            self.tx_cond.notify_all()
        return True

    def _resequence(self, m: Any) -> bytes:
        """Lockstep: one of libmavsdk's frames packed again in sequence with ours (frames
        dropped here and our TIMESYNC answers would otherwise show as lost frames)."""
        mav = self._ts_mav
        buf = bytes(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        m._msgbuf = bytearray(buf)  # the tlog logs what was sent
        return buf

    def expect_setpoint(self, vx: float, vy: float, vz: float, yaw_rad: float) -> None:
        """Lockstep: the backend is about to give libmavsdk this setpoint; let one frame of
        it leave (and no re-send of an earlier one)."""
        with self._lock:
            self._expected = _setpoint_key(vx, vy, vz, yaw_rad)

    def wait_setpoint_sent(self, timeout_s: float) -> bool:
        """Lockstep: wait (host time) until the expected setpoint has left; False if not."""
        with self.tx_cond:
            return self.tx_cond.wait_for(lambda: self._expected is None, timeout_s)

    def send_timesync(self, tc1_ns: int, ts1_ns: int) -> None:
        """Lockstep: our TIMESYNC answer (``ts1`` echoed), in libmavsdk's name."""
        with self._lock:
            buf = bytes(self._ts_mav.timesync_encode(tc1_ns, ts1_ns).pack(self._ts_mav))
            self._ts_mav.seq = (self._ts_mav.seq + 1) % 256
            if self._tlog is not None:
                self._tlog.write(buf)
            self.counters["tx_frames"] += 1
            self.counters["tx_timesync_answers"] += 1
            self._write(buf)

    def release(self, frame: bytes, msg: Any) -> None:
        """Lockstep: hand one held frame to libmavsdk (and the tlog); a released answer
        ends the wait of the request it answers."""
        with self._lock:
            if self._tlog is not None:
                self._tlog.write(frame)
            typ = msg.get_type()
            if typ == "COMMAND_ACK":
                self._answered(("COMMAND_LONG", int(msg.command)), ("COMMAND_INT", int(msg.command)))
            elif typ == "PARAM_VALUE":
                self._answered(("PARAM", 0))
            elif typ == "HEARTBEAT":
                self._answered(*[k for k in self.awaiting if k[0] == "SET_MODE"])
        if self._sdk is not None and not self._closed.is_set():
            self._sdk.pass_received_raw_bytes(frame)

    def _answered(self, *keys: tuple[str, int]) -> None:
        for k in keys:
            if k in self.awaiting:
                del self.awaiting[k]
                self.tx_cond.notify_all()

    def _write(self, data: bytes) -> None:
        """Under the lock: the bytes to the socket."""
        try:
            if self.conn is not None:
                self.conn.write(data)
        except OSError:
            self.counters["tx_errors"] += 1  # nobody listening yet; the heartbeat watchdog tells

    def _rx_loop(self) -> None:
        while not self._closed.is_set():
            try:
                ready, _, _ = select.select([self.conn.fd], [], [], _POLL_S)
                data = self.conn.recv(65535) if ready else b""
            except (OSError, ValueError):
                if self._closed.is_set():
                    return
                self._closed.wait(_POLL_S)  # a transient error (ICMP refused): try again
                continue
            if not data:
                continue
            data = bytes(data)
            self.counters["rx_datagrams"] += 1
            msgs, cut = parse_frames(self._mav, data)
            mono = self.host.monotonic()
            with self._lock:
                for m in msgs:
                    if m.get_type() == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                        self.counters["rx_bad_frames"] += 1
                        continue
                    self.counters["rx_frames"] += 1
                    if self.lockstep:
                        self.inbox.put((bytes(m.get_msgbuf()), m), mono)
                    elif self._tlog is not None:
                        self._tlog.write(bytes(m.get_msgbuf()))
                if cut:
                    self.counters["rx_bad_frames"] += 1
            if not self.lockstep and not self._closed.is_set():
                self._sdk.pass_received_raw_bytes(data)

    def stop_receiving(self) -> None:
        """Stop handing bytes to libmavsdk (before it is destroyed)."""
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        """Stop, close the socket, flush and close the tlog; never raises."""
        self.stop_receiving()
        with self._lock:
            if self.conn is not None:
                try:
                    self.conn.close()
                except OSError:
                    pass
                self.conn = None
            if self._tlog is not None:
                self._tlog.close()


def _setpoint_key(vx: float, vy: float, vz: float, yaw_rad: float) -> tuple[float, ...]:
    """A velocity setpoint as its frame carries it (float32), to match sent to asked."""
    return tuple(struct.unpack("<4f", struct.pack("<4f", vx, vy, vz, yaw_rad)))


def _same(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    # libmavsdk converts the yaw to radians itself: allow its rounding, nothing more.
    return all(abs(x - y) <= 1e-6 * max(1.0, abs(y)) for x, y in zip(a, b, strict=True))
