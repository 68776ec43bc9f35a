"""The MAVSDK backend's own link, for the flight's ``.tlog``: libmavsdk on a ``raw://``
connection, this module on the socket.

MAVSDK 4.x shows no raw frames on its own connections (MavlinkDirect gives JSON fields,
re-encoded they would not be the frames on the wire). On ``raw://`` it takes received bytes
(``Mavsdk.pass_received_raw_bytes``) and hands over every frame it sends
(``Mavsdk.subscribe_raw_bytes_to_be_sent``), so the socket is ours: pymavlink's connection
for the same URL the pymavlink backend opens. Every valid frame received and every frame
sent is written to the tlog in the pymavlink backend's format (``link.Tlog``: 8-byte
big-endian UNIX microseconds, then the frame), then passed on.
"""

from __future__ import annotations

import os
import select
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

RAW_URL = "raw://"  # libmavsdk's connection for bytes its caller moves
_POLL_S = 0.1  # how soon the receiver sees close()


class RawLink(TlogHolder):
    """The socket of ``url`` (pymavlink's form) between libmavsdk and the autopilot, with
    the tlog of both directions. Counters: ``rx_datagrams``, ``rx_frames`` (valid, logged),
    ``rx_bad_frames``, ``tx_frames``, ``tx_errors``."""

    def __init__(self, url: str, host: HostClock, tlog: str | Path | BinaryIO) -> None:
        self.url = url
        self.host = host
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
        }

    def open(self) -> None:
        """Open the socket and the tlog (before libmavsdk gets its ``raw://`` connection)."""
        try:
            self.conn = mavutil.mavlink_connection(self.url, dialect="ardupilotmega")
        except Exception as e:  # socket errors, bad device
            raise ConnectTimeout(f"cannot open {self.url}: {e}") from None
        self._tlog = Tlog(self._tlog_target, self.host)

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
            for m in msgs:
                if self._tlog is not None:
                    self._tlog.write(bytes(m.get_msgbuf()))
                self.counters["tx_frames"] += 1
            try:
                if self.conn is not None:
                    self.conn.write(data)
            except OSError:
                self.counters["tx_errors"] += (
                    1  # nobody listening yet; the heartbeat watchdog reports a lost link
                )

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
            with self._lock:
                for m in msgs:
                    if m.get_type() == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                        self.counters["rx_bad_frames"] += 1
                    elif self._tlog is not None:
                        self._tlog.write(bytes(m.get_msgbuf()))
                        self.counters["rx_frames"] += 1
                if cut:
                    self.counters["rx_bad_frames"] += 1
            if not self._closed.is_set():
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
