"""Readings from a companion-computer sensor: a serial line or UDP datagrams. The odour
sensor's formats are below; the anemometer's (``--wind``) are in :mod:`.wind` and share
everything else here (stamping, reordering, malformed and stale handling).

Formats (ASCII / UTF-8 JSON, one reading per line or datagram):

* serial: ``<value>`` or ``<sensor_time_s> <value>`` (space, tab or comma between), each
  line ending in ``\\n`` (``\\r\\n`` is fine). Blank lines are ignored.
* udp: one JSON object per datagram, ``{"value": 1.23}`` with optional ``"t_s"`` (the
  sensor's own clock, s) and ``"next_t_s"`` (below); other keys are ignored.

The value is in the sensor's units (what ``sensor.threshold`` is compared with); it must be
a finite number. Each reading is stamped on arrival with *vehicle* time (the clock the
source is started with), so its age is comparable with the autopilot's data. The sensor's
own time is only used to drop a datagram that arrives after a newer one (reordered); a
jump back of more than :data:`REORDER_WINDOW_S` is a sensor restart and is accepted.

A malformed line or datagram never counts as a reading: it is counted in :meth:`stats`
and warned about once. Readings that arrived before :meth:`OdourSource.start` (before the
vehicle's clock was known) are discarded.

Lockstep (``start(..., lockstep=True)``, against ``plume-pilot sitl --lockstep`` only): a
datagram with ``"next_t_s"`` is *sim-clocked* (the bundled SITL's companion port): its
``t_s`` is on the vehicle's clock and ``next_t_s`` is when the sensor's next reading is due
(``null``: none follows). Such a reading is stamped with its own ``t_s``, not on arrival, and
kept if it arrived before start (its stamp needs no clock); :meth:`OdourSource.at` gives the
newest stamped at or before a vehicle time, and :meth:`OdourSource.wait_due` waits (on the
reader's condition, wall ``timeout_s``) until every reading due by then has arrived. The
simulator sends a reading before the MAVLink of the same step, so one that is due has been
sent: the flight then depends on the seed alone, not on when the datagrams were read. A due
reading that does not come within the timeout is counted (``late``) and not waited for again.
Free-running, and for a sensor without ``next_t_s``, nothing changes.
"""

from __future__ import annotations

import abc
import math
import socket
import sys
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from plume_common.connection import udp_host_port
from plume_pilot.sensors.readings import (
    MAX_DATAGRAM_BYTES,
    MAX_LINE_BYTES,
    MalformedReading,
    Reading,
    _json_number,
    _number,
    datagram_fields,
    datagram_reading,
    line_fields,
)
from plume_pilot.sensors.wind import parse_wind_datagram, parse_wind_line

# A sensor time this far behind the previous one is a sensor restart, not a reordered datagram.
REORDER_WINDOW_S = 1.0
# Readings kept for odour_peak_since (several runner steps even at 100 Hz).
HISTORY_LEN = 1000
# How often the reader threads look at the closed flag (wall time, only delays close()).
_POLL_S = 0.05

DEFAULT_BAUD = 115200


def parse_line(raw: bytes) -> Reading | None:
    """One serial line (without its ``\\n``) -> a reading; None for a blank line."""
    parsed = line_fields(raw)
    if parsed is None:
        return None
    text, fields = parsed
    if len(fields) == 1:
        return Reading(_number(fields[0], "value"))
    if len(fields) == 2:
        return Reading(_number(fields[1], "value"), _number(fields[0], "sensor_time_s"))
    raise MalformedReading(f"expected '<value>' or '<sensor_time_s> <value>', got {text[:40]!r}")


def parse_datagram(raw: bytes) -> Reading:
    """One UDP datagram -> a reading: ``{"value": <number>, "t_s": <number, optional>}``."""
    obj, t = datagram_fields(raw, ("value",))
    return datagram_reading(obj, _json_number(obj, "value"), t)


def _stderr_warning(text: str) -> None:
    print(f"plume-pilot: warning: {text}", file=sys.stderr, flush=True)


class OdourSource(abc.ABC):
    """A reader thread that stamps readings with vehicle time and keeps the recent ones.

    Lifecycle: construct (opens the port or binds the socket: errors surface at once, as
    ``OSError``), :meth:`start` with the vehicle's clock once it is connected, :meth:`close`.
    Everything else is thread-safe and non-blocking.
    """

    def __init__(self, name: str, warn: Callable[[str], None] | None = None, what: str = "odour") -> None:
        self.name = name
        self.what = what  # "odour" or "wind": names the sensor in warnings
        self._warn = warn or _stderr_warning
        self._cond = threading.Condition()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock: Callable[[], float] | None = None
        # (vehicle time, value): a concentration (odour) or (north, east) m/s (wind).
        self._hist: deque[tuple[float, Any]] = deque(maxlen=HISTORY_LEN)
        self._last_sensor_t: float | None = None
        self._readings = 0
        self._malformed = 0
        self._reordered = 0
        self._discarded_at_start = 0
        self._warned: set[str] = set()
        self._lockstep = False  # sim-clocked readings are ordered by their own stamps
        self._due_s: float | None = None  # the newest sim-clocked reading's next_t_s
        self._late = 0  # due readings that did not come within wait_due's timeout
        self._late_due_s: float | None = None  # the due time last given up on

    # ---- the medium (subclasses)
    @abc.abstractmethod
    def _receive(self) -> list[Reading | MalformedReading]:
        """Block at most about ``_POLL_S`` for input; the readings (or the reasons they were
        not readings) that arrived."""

    @abc.abstractmethod
    def _flush(self) -> int:
        """Drop input pending before start; how much (datagrams, bytes). In lockstep a
        sim-clocked reading pending is taken instead (:meth:`_take`), not dropped."""

    @abc.abstractmethod
    def _close_medium(self) -> None: ...

    # ---- lifecycle
    def start(self, vehicle_time_s: Callable[[], float], *, lockstep: bool = False) -> None:
        """Start reading; each reading is stamped with ``vehicle_time_s()`` on arrival (in
        ``lockstep`` a sim-clocked one with its own time: see the module's docstring)."""
        if self._thread is not None:
            return
        self._clock = vehicle_time_s
        self._lockstep = bool(lockstep)
        self._discarded_at_start = self._flush()
        self._thread = threading.Thread(target=self._run, name=f"{self.what} {self.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_medium()
        with self._cond:
            self._cond.notify_all()

    def _run(self) -> None:
        while not self._closed.is_set():
            try:
                items = self._receive()
            except OSError as e:
                if self._closed.is_set():
                    return
                # The device went away (USB unplugged): no more readings, which the
                # stale-reading failsafe handles; say so once.
                self._warn_once("io", f"{self.what} {self.name}: read failed ({e}); no more readings")
                return
            for item in items:
                self._take(item)

    def _take(self, item: Reading | MalformedReading) -> None:
        if isinstance(item, MalformedReading):
            with self._cond:
                self._malformed += 1
            self._warn_once(
                "malformed",
                f"{self.what} {self.name}: malformed reading ignored ({item}); further ones counted",
            )
            return
        assert self._clock is not None  # start() set it before the reader thread began
        sim = self._lockstep and item.next_t_s is not None and item.sensor_t_s is not None
        t_vehicle = item.sensor_t_s if sim and item.sensor_t_s is not None else self._clock()
        with self._cond:
            prev = self._last_sensor_t
            if item.sensor_t_s is not None and prev is not None:
                if prev - REORDER_WINDOW_S < item.sensor_t_s <= prev:
                    self._reordered += 1
                    return
                if sim and item.sensor_t_s <= prev:
                    # A restart: the stamps kept are on a clock that no longer runs.
                    self._hist = deque(
                        ((t, c) for t, c in self._hist if t <= item.sensor_t_s), maxlen=HISTORY_LEN
                    )
            if item.sensor_t_s is not None:
                self._last_sensor_t = item.sensor_t_s
            if sim:
                self._due_s = item.next_t_s
            self._hist.append((t_vehicle, item.value))
            self._readings += 1
            self._cond.notify_all()

    def _warn_once(self, key: str, text: str) -> None:
        with self._cond:
            if key in self._warned:
                return
            self._warned.add(key)
        self._warn(text)

    # ---- what the vehicle wrapper reads
    def latest(self) -> tuple[float, Any] | None:
        """(vehicle time stamped, value) of the newest reading, None before the first."""
        with self._cond:
            return self._hist[-1] if self._hist else None

    @property
    def sim_clocked(self) -> bool:
        """Lockstep, and the readings carry their sim time (:meth:`at`, :meth:`wait_due`)."""
        with self._cond:
            return self._lockstep and self._due_s is not None

    def at(self, t_s: float) -> tuple[float, Any] | None:
        """(stamp, value) of the newest reading stamped at or before vehicle time ``t_s``
        (sim-clocked readings: the simulator runs ahead of the pilot), None if none."""
        with self._cond:
            for t, v in reversed(self._hist):
                if t <= t_s + 1e-9:
                    return t, v
        return None

    def wait_due(self, t_s: float, timeout_s: float) -> bool:
        """Sim-clocked: block until every reading due at or before vehicle time ``t_s`` has
        been taken (wall ``timeout_s``; a due reading that misses it is counted late and
        not waited for again). False if one is missing. Otherwise True at once."""
        with self._cond:
            if not (self._lockstep and self._due_s is not None):
                return True

            def arrived() -> bool:
                return self._due_s is None or self._due_s > t_s + 1e-9 or self._closed.is_set()

            if arrived():
                return True
            if self._late_due_s == self._due_s:
                return False
            if self._cond.wait_for(arrived, timeout=timeout_s):
                return True
            self._late += 1
            self._late_due_s = self._due_s
            return False

    def peak_since(self, t_s: float, until_s: float | None = None) -> float | None:
        """The strongest reading stamped at or after vehicle time ``t_s`` (and at or before
        ``until_s``, if given: sim-clocked readings may be stamped ahead) (None if none).

        At, too: a stamp is the vehicle time last received, so a reading that arrived just
        after the caller's snapshot at ``t_s`` carries ``t_s`` itself. Such a reading may
        have been in the previous step's peak as well; a peak counted twice is harmless, a
        puff missed is not."""
        hi = math.inf if until_s is None else until_s + 1e-9
        with self._cond:
            vals = [c for t, c in self._hist if t_s - 1e-9 <= t <= hi]
        return max(vals) if vals else None

    def forget_after(self, t_s: float) -> None:
        """Drop readings stamped after ``t_s``: the vehicle clock went back (a reboot), so
        their stamps are on a clock that no longer runs."""
        with self._cond:
            self._hist = deque(((t, c) for t, c in self._hist if t <= t_s), maxlen=HISTORY_LEN)
            if self._due_s is not None and self._due_s > t_s:
                self._due_s = None  # the next due time is on that clock too

    def wait_for_readings(self, n: int, timeout_s: float) -> bool:
        """Block until ``n`` readings have been taken in all (wall ``timeout_s``); tests and
        scripts use it to stay in step with a sender."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._readings >= n or self._closed.is_set(), timeout=timeout_s
            ) and (self._readings >= n)

    def stats(self) -> dict:
        """Counts for the flight's record: readings taken, malformed, reordered (dropped),
        discarded at start (datagrams; bytes for serial), the newest sensor time seen, whether
        the readings were ordered by their sim time (lockstep) and the due ones that came late
        (0 for a flight that is its seed's alone)."""
        with self._cond:
            return {
                "source": self.name,
                "readings": self._readings,
                "malformed": self._malformed,
                "reordered": self._reordered,
                "discarded_at_start": self._discarded_at_start,
                "last_sensor_t_s": self._last_sensor_t,
                "sim_clocked": self._lockstep and self._due_s is not None,
                "late": self._late,
            }


class UdpOdourSource(OdourSource):
    """One JSON reading per datagram, received on ``host:port`` (port 0: any free port,
    see :attr:`address`); ``parse`` reads one (the odour's by default)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        warn: Callable[[str], None] | None = None,
        parse: Callable[[bytes], Reading] = parse_datagram,
        what: str = "odour",
    ) -> None:
        self._parse = parse
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError:
            self._sock.close()
            raise
        self._sock.settimeout(_POLL_S)
        self.address: tuple[str, int] = self._sock.getsockname()
        super().__init__(f"udp:{host}:{self.address[1]}", warn, what)

    def _receive(self) -> list[Reading | MalformedReading]:
        try:
            # One byte more than allowed, so an oversized datagram is seen as such.
            raw = self._sock.recv(MAX_DATAGRAM_BYTES + 1)
        except TimeoutError:
            return []
        try:
            return [self._parse(raw)]
        except MalformedReading as e:
            return [e]

    def _flush(self) -> int:
        n = 0
        self._sock.setblocking(False)
        try:
            while True:
                try:
                    raw = self._sock.recv(MAX_DATAGRAM_BYTES + 1)
                except BlockingIOError:
                    return n
                if self._lockstep:
                    try:
                        r = self._parse(raw)
                    except MalformedReading:
                        r = None
                    if r is not None and r.next_t_s is not None:
                        self._take(r)  # stamped with its sim time: no clock needed
                        continue
                n += 1
        finally:
            self._sock.settimeout(_POLL_S)

    def _close_medium(self) -> None:
        self._sock.close()


class SerialOdourSource(OdourSource):
    """One ASCII reading per line from a serial port (pyserial)."""

    def __init__(
        self,
        port: str,
        baud: int = DEFAULT_BAUD,
        *,
        warn: Callable[[str], None] | None = None,
        parse: Callable[[bytes], Reading | None] = parse_line,
        what: str = "odour",
    ) -> None:
        import serial  # pyserial: only needed when a serial sensor is used

        self._parse = parse
        self._serial = serial.Serial(port, baud, timeout=_POLL_S)
        self._buf = bytearray()
        self._overlong = False  # inside a line already reported as too long
        super().__init__(f"serial:{port}:{baud}", warn, what)

    def _receive(self) -> list[Reading | MalformedReading]:
        chunk = self._serial.read(max(1, self._serial.in_waiting))
        if not chunk:
            return []
        self._buf += chunk
        out: list[Reading | MalformedReading] = []
        while (i := self._buf.find(b"\n")) >= 0:
            line = bytes(self._buf[:i])
            del self._buf[: i + 1]
            if self._overlong:  # the end of a line already counted as malformed
                self._overlong = False
                continue
            try:
                r = self._parse(line)
            except MalformedReading as e:
                out.append(e)
                continue
            if r is not None:
                out.append(r)
        if len(self._buf) > MAX_LINE_BYTES and not self._overlong:
            # No newline in sight: count the line once, skip to its end.
            out.append(MalformedReading(f"line longer than {MAX_LINE_BYTES} bytes"))
            self._overlong = True
        if self._overlong:
            self._buf.clear()
        return out

    def _flush(self) -> int:
        pending = self._serial.read(self._serial.in_waiting) if self._serial.in_waiting else b""
        # A line cut by the flush would be malformed: skip its rest, up to the next newline.
        self._overlong = bool(pending) and not pending.endswith(b"\n")
        return len(pending)

    def _close_medium(self) -> None:
        self._serial.close()

    def close(self) -> None:
        self._closed.set()
        try:
            self._serial.cancel_read()  # wake a read blocked in select()
        except (AttributeError, OSError):
            pass
        super().close()


@dataclass(frozen=True)
class OdourSpec:
    """Where a sensor's readings come from: ``mavlink`` (through the autopilot: odour
    NAMED_VALUE_FLOAT "ODOR", wind WIND_COV / WIND), ``serial`` (``path``, ``baud``) or ``udp``
    (``host``, ``port``). ``sensor``: ``odour`` or ``wind`` (which formats are read)."""

    kind: str
    path: str = ""
    baud: int = DEFAULT_BAUD
    host: str = ""
    port: int = 0
    sensor: str = "odour"

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.path}:{self.baud}"
        if self.kind == "udp":
            return f"udp:{self.host}:{self.port}"
        return self.kind

    def open(self, warn: Callable[[str], None] | None = None) -> OdourSource | None:
        """The source (port opened / socket bound; OSError if that fails), None for mavlink."""
        line, datagram = parse_line, parse_datagram
        if self.sensor == "wind":
            line, datagram = parse_wind_line, parse_wind_datagram
        if self.kind == "serial":
            return SerialOdourSource(self.path, self.baud, warn=warn, parse=line, what=self.sensor)
        if self.kind == "udp":
            return UdpOdourSource(self.host, self.port, warn=warn, parse=datagram, what=self.sensor)
        return None


_FORMS = "mavlink, serial:PATH[:BAUD] or udp:HOST:PORT"


def parse_odour_spec(text: str) -> OdourSpec:
    """``mavlink`` | ``serial:/dev/ttyUSB0[:115200]`` | ``udp:0.0.0.0:PORT`` -> OdourSpec.
    Raises ValueError naming ``odour`` and what is wrong."""
    return _parse_spec(text, "odour")


def parse_wind_spec(text: str) -> OdourSpec:
    """The same forms for the wind (``--wind``): ``mavlink`` is the autopilot's estimate,
    ``serial:`` / ``udp:`` an anemometer (:mod:`.wind`). Raises ValueError naming ``wind``."""
    return _parse_spec(text, "wind")


def _parse_spec(text: str, what: str) -> OdourSpec:
    kind, sep, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind == "mavlink" and not sep:
        return OdourSpec("mavlink", sensor=what)
    if kind == "serial" and rest:
        rest = rest[2:] if rest.startswith("///") else rest  # serial:///dev/ttyUSB0 form
        path, colon, baud = rest.rpartition(":")
        if not colon or not baud.isdigit():
            path, baud = rest, str(DEFAULT_BAUD)
        if not path:
            raise ValueError(f"{what}: serial needs a device path ({_FORMS}), got {text!r}")
        b = int(baud)
        if b <= 0:
            raise ValueError(f"{what}: serial baud rate must be > 0, got {text!r}")
        return OdourSpec("serial", path=path, baud=b, sensor=what)
    if kind == "udp" and rest:
        host, port = udp_host_port(text, what)
        return OdourSpec("udp", host=host, port=port, sensor=what)
    raise ValueError(f"{what}: expected {_FORMS}, got {text!r}")
