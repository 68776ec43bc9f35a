"""The MAVLink connection: opening the link (its connection string parsed by
plume_common.connection), sending (one lock for all writes), receiving, and the ``.tlog``
of every frame received and sent.

The tlog is the standard telemetry-log format (8-byte big-endian UNIX microseconds, then
the raw frame) that pymavlink / MAVProxy / mavlogdump read.
"""

from __future__ import annotations

import functools
import logging
import os
import struct
import threading
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO, cast

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from plume_common.mavlink_frames import parse_frames  # noqa: E402
from plume_common.signing import signing_timestamp, verify_signature  # noqa: E402
from plume_pilot.vehicle.base import ConnectTimeout  # noqa: E402
from plume_pilot.vehicle.mavlink.clock import HostClock  # noqa: E402

_log = logging.getLogger("plume_pilot.vehicle")


class TlogHolder:
    """What a link tells of its tlog (``_tlog``, None until it is opened)."""

    _tlog: Tlog | None

    @property
    def log_error(self) -> OSError | None:
        """Why the tlog stopped (None: it has not)."""
        return None if self._tlog is None else self._tlog.error

    @property
    def log_name(self) -> str:
        return "" if self._tlog is None else self._tlog.name


class Link(TlogHolder):
    """One MAVLink connection and its tlog. ``send`` and the tlog share one lock, so frames
    from the receiver, the stream and the commands never interleave."""

    def __init__(
        self,
        url: str,
        *,
        host: HostClock,
        source_system: int,
        source_component: int,
        tlog: str | Path | BinaryIO | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.url = url
        self.host = host
        self.signing_key = signing_key
        self.counters = {"bad_frames": 0, "rejected_signature": 0, "unknown_msgid": 0}
        self.source_system, self.source_component = source_system, source_component
        # A pymavlink connection (untyped: Any), None until open() and after close().
        self.conn: Any = None
        self._tlog_path = tlog
        self._tlog: Tlog | None = None
        self.tx = threading.Lock()  # writes and tlog
        self._datagrams = False  # UDP: parse each datagram on its own

    @property
    def is_open(self) -> bool:
        return self.conn is not None

    @property
    def mav(self):
        return self.conn.mav

    def open(self) -> None:
        url = self.url
        kwargs = {}
        if url.startswith("/dev/") or url.upper().startswith("COM"):
            dev, _, baud = url.partition(":")
            url, kwargs = dev, {"baud": int(baud or 57600)}
        try:
            self.conn = mavutil.mavlink_connection(
                url,
                source_system=self.source_system,
                source_component=self.source_component,
                dialect="ardupilotmega",
                **kwargs,
            )
        except Exception as e:  # socket errors, bad device
            raise ConnectTimeout(f"cannot open {self.url}: {e}") from None
        self.conn.mav.set_send_callback(self._on_send)
        # A bad frame is reported (and skipped) rather than raised, which would lose the
        # rest of its datagram.
        self.conn.mav.robust_parsing = True
        if self.signing_key is not None:
            # Sign what we send; accept only frames signed with the key (no unsigned callback).
            self.conn.setup_signing(
                self.signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=None,
                initial_timestamp=signing_timestamp(self.host.time()),
                link_id=0,
            )
            # our outgoing timestamp is advanced by sends on other threads: the write lock
            check = functools.partial(verify_signature, timestamp_lock=self.tx)
            self.conn.mav.check_signature = types.MethodType(check, self.conn.mav)
        self._datagrams = isinstance(self.conn, mavutil.mavudp)
        if self._tlog_path is not None:
            self._tlog = Tlog(self._tlog_path, self.host)

    def local_port(self) -> int | None:
        """The local UDP port (None for serial / TCP)."""
        port: Any = getattr(self.conn, "port", None)  # a socket, for UDP
        try:
            return int(port.getsockname()[1])
        except (AttributeError, OSError, TypeError, IndexError):
            return None

    # ------------------------------------------------------------------ tlog
    def log_received(self, msg) -> None:
        with self.tx:
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf())

    def _on_send(self, msg, *args, **kwargs) -> None:
        # Called by pymavlink after packing, under self.tx (all sends take it).
        if self._tlog is not None:
            self._tlog.write(msg.get_msgbuf())

    # ------------------------------------------------------------------ tx / rx
    def send(self, fn: Callable, *args) -> None:
        """Call a pymavlink ``*_send`` method of ``self.mav`` under the write lock."""
        with self.tx:
            try:
                fn(*args)
            except OSError:
                pass  # link down (e.g. nobody listening yet); the heartbeat watchdog reports it

    def send_heartbeat(self) -> None:
        self.send(
            self.conn.mav.heartbeat_send,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )

    def receive(self, timeout_s: float) -> list:
        """The valid messages of the next datagram (UDP) or the next message (serial, TCP);
        empty if nothing arrived within ``timeout_s``. Raises OSError, struct.error or
        ValueError on a broken link."""
        if not self._datagrams:
            msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
            return [] if msg is None else self._valid([msg])
        if not self.conn.select(timeout_s):
            return []
        data = self.conn.recv()  # one datagram; a udpin link also learns its peer here
        if not data:
            return []
        if self.conn.first_byte:
            self.conn.auto_mavlink_version(data)
        # Not posted to pymavlink's own bookkeeping (conn.messages, its loss counts, each
        # message's wall-clock _timestamp): the pilot reads none of it, and posting was a
        # sixth of the receive thread's work. The pilot's counts are decode._count_frame's.
        return self._valid(self.parse_datagram(data))

    def parse_datagram(self, data: bytes) -> list:
        """Every frame in one UDP datagram, parsed on its own. A datagram holds whole frames,
        so a partial frame left at its end is garbage: carried over (as pymavlink does) its
        length byte would swallow the next datagrams' valid frames."""
        mav = self.conn.mav
        if mav.robust_parsing and mav.callback is None:
            msgs, cut = parse_frames(mav, data)
            if cut:
                self.counters["bad_frames"] += 1  # a frame cut short, dropped with the datagram
            return msgs
        _reset_parser(mav)
        try:
            msgs = mav.parse_buffer(data) or []
            if mav.buf_len() > 0:
                self.counters["bad_frames"] += 1
            return msgs
        except mavlink.MAVError:  # robust parsing reports bad frames as BAD_DATA; a backstop
            self.counters["bad_frames"] += 1
            return []
        finally:
            _reset_parser(mav)

    def _valid(self, msgs: list) -> list:
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                bad = "signature" in str(getattr(m, "reason", ""))
                self.counters["rejected_signature" if bad else "bad_frames"] += 1
            elif isinstance(m, mavlink.MAVLink_unknown):
                # An id not in the dialect: pymavlink checks neither its CRC nor its signature.
                self.counters["unknown_msgid"] += 1
            else:
                out.append(m)
        return out

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
        with self.tx:
            if self._tlog is not None:
                self._tlog.close()


class Tlog:
    """The flight log (a path, or a binary file object the caller owns). Writing never
    raises: logging must never stop reception. The first failure (disk full, device gone)
    is warned about once, writing stops, and :attr:`error` keeps it for the vehicle to
    report."""

    def __init__(self, target: str | Path | BinaryIO, host: HostClock) -> None:
        self.host = host
        self.error: OSError | None = None
        self._f: BinaryIO | None
        if hasattr(target, "write"):
            self._f, self._owned = cast(BinaryIO, target), False
            self.name = str(getattr(target, "name", type(target).__name__))
        else:
            self._f, self._owned = open(target, "wb"), True
            self.name = str(target)

    def write(self, msgbuf: bytes) -> None:
        if self._f is None:
            return
        try:
            self._f.write(struct.pack(">Q", int(self.host.time() * 1e6)) + msgbuf)
        except (OSError, ValueError) as e:
            self._stop(e)

    def close(self) -> None:
        """Flush and close (a caller's file object is flushed, not closed); never raises."""
        if self._f is None:
            return
        try:
            if self._owned:
                self._f.close()
            else:
                self._f.flush()
        except (OSError, ValueError) as e:
            self._stop(e)
        self._f = None

    def _stop(self, e: Exception) -> None:
        err = e if isinstance(e, OSError) else OSError(str(e))
        if self.error is None:
            self.error = err
            _log.warning(
                "flight log %s: %s; logging stopped, reception goes on", self.name, err.strerror or err
            )
        f, self._f = self._f, None
        if self._owned and f is not None:
            try:
                f.close()  # the buffered data cannot be written either; frees the descriptor
            except (OSError, ValueError):
                pass


def _reset_parser(mav) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class GuardedLoop:
    """A daemon thread that runs ``_run`` until ``closed`` is set. An exception out of
    ``_run`` (one odd frame, or a bug in handling it) never kills the thread: it is counted
    (``errors``, ``last_error``) and ``_run`` starts again."""

    def __init__(self, name: str, closed: threading.Event) -> None:
        self.closed = closed
        self.errors = 0
        self.last_error = ""
        self.thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> None:
        self.thread.start()

    def _loop(self) -> None:
        while not self.closed.is_set():
            try:
                self._run()
            except Exception as e:  # keep the thread going whatever happens
                self.errors += 1
                self.last_error = repr(e)
                self.closed.wait(0.001)

    def _run(self) -> None:
        raise NotImplementedError


class Receiver(GuardedLoop):
    """The receiver thread: every valid message goes to ``on_message(msg, mono)`` (which
    also logs it, after handling it)."""

    def __init__(
        self, link: Link, on_message: Callable[[object, float], None], closed: threading.Event
    ) -> None:
        super().__init__("mavlink-rx", closed)
        self.link, self.on_message = link, on_message

    def _run(self) -> None:
        while not self.closed.is_set():
            try:
                msgs = self.link.receive(0.05)
            except (OSError, struct.error, ValueError):
                self.closed.wait(0.01)
                continue
            for msg in msgs:
                self.on_message(msg, self.link.host.monotonic())
