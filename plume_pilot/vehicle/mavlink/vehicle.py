"""``MavlinkVehicle``: the :class:`Vehicle` for PX4 and ArduPilot over MAVLink (pymavlink),
assembled from the link, the decoder, the setpoint stream and the commander.

One receiver thread parses everything the autopilot sends (and writes the ``.tlog``); one
stream thread owns the setpoint stream. Everything runs on *vehicle* time; host time comes
from one injected :class:`HostClock`. In lockstep (``lockstep=True``, for the bundled SITL's
``--lockstep``) there is no stream thread and the caller's thread applies the messages: see
:mod:`plume_pilot.vehicle.mavlink.lockstep`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from plume_common.connection import normalize_url
from plume_pilot.vehicle.base import Autopilot, ConnectTimeout, LogWriteFailed, Telemetry, Vehicle
from plume_pilot.vehicle.mavlink import decode
from plume_pilot.vehicle.mavlink.clock import HostClock, SystemClock, VehicleClock
from plume_pilot.vehicle.mavlink.commands import Commander
from plume_pilot.vehicle.mavlink.decode import VehicleState, mavlink
from plume_pilot.vehicle.mavlink.link import Link, Receiver
from plume_pilot.vehicle.mavlink.lockstep import Inbox
from plume_pilot.vehicle.mavlink.stream import SetpointStream, stream_stats

# Lockstep connect: vehicle seconds to wait for a stream that flows by default before asking
# for it (ArduCopter sends nothing on a port whose SRx_ rates are 0).
LOCKSTEP_STREAM_WAIT_S = 1.25


def wait_for_lockstep_streams(
    ready: Callable[[], bool],
    t_s: Callable[[], float | None],
    echoed: Callable[[], bool],
    apply_next: Callable[[float], object],
    request_missing: Callable[[], object],
    monotonic: Callable[[], float],
    timeout_s: float,
) -> None:
    """In lockstep the SITL runs as fast as we echo: wait for the streams that flow by
    default for LOCKSTEP_STREAM_WAIT_S of vehicle time (at most min(timeout_s, 5 s) of
    wall time, which a fast SITL outran), ask for what is missing, then wait as long again
    for it; and ask once more. Both backends connect this way."""
    w1 = monotonic()
    for attempt in range(2):
        t0_s = t_s()
        while not ready() and monotonic() - w1 < min(timeout_s, 5.0):
            now_s = t_s()
            if echoed() and now_s is not None:
                t0_s = now_s if t0_s is None else t0_s
                if now_s - t0_s >= LOCKSTEP_STREAM_WAIT_S:
                    break
            apply_next(0.05)
        if ready():
            break
        if attempt == 0:
            request_missing()
    request_missing()


def wait_lockstep_step(
    t_s: float,
    timeout_s: float,
    *,
    stopped: Callable[[], bool],
    inbox: Inbox,
    message_of: Callable[[Any], Any],
    state: VehicleState,
    clock: VehicleClock,
    cond: threading.Condition,
    apply_next: Callable[[float], object],
    monotonic: Callable[[], float],
) -> None:
    """wait_until in lockstep, for both backends: apply messages until vehicle time reaches
    ``t_s`` and the rest of that step (everything stamped no later); hold the first message
    stamped later. A link silent for ``timeout_s`` of host time ends the wait, stalled.
    ``message_of`` takes the pymavlink message from an inbox item."""
    w0 = monotonic()
    reboots = clock.reboots
    while not stopped():
        item = inbox.peek(0.02)
        if item is None:
            silent_s = monotonic() - max(inbox.last_arrival_mono or w0, w0)
            if silent_s >= timeout_s:
                with cond:
                    clock.stall_s = silent_s
                return
            continue
        t = clock.t_s
        if t is not None and t >= t_s - 1e-6:
            stamp = decode.stamp_ms(state, message_of(item))
            if stamp is not None and stamp > round(t * 1000):
                return  # the next step: held until the next wait
        apply_next(0.0)
        if clock.reboots != reboots:
            return  # vehicle time went back: t_s is on the old clock


class MavlinkVehicle(Vehicle):
    """A PX4 or ArduPilot vehicle over MAVLink (pymavlink).

    ``tlog`` (a path, or a binary file object) records every frame received and sent,
    timestamped, in the standard telemetry-log format that pymavlink / MAVProxy /
    mavlogdump read. A failing log never stops reception: it stops logging and is raised
    once as LogWriteFailed from the next telemetry() / wait_until(). ``host_clock`` is the
    computer's clock (default: the real one). ``signing_key`` (32 bytes) turns on MAVLink 2
    signing: everything sent is signed, and unsigned or wrongly signed frames are dropped.
    ``lockstep`` (for ``plume-pilot sitl --lockstep`` only; a real autopilot never runs in
    lockstep): the flight depends on vehicle time alone, so a seeded flight repeats exactly
    (:mod:`plume_pilot.vehicle.mavlink.lockstep`).
    """

    def __init__(
        self,
        url: str = "udpin:0.0.0.0:14540",
        *,
        tlog: str | Path | BinaryIO | None = None,
        setpoint_rate_hz: float = 25.0,
        source_system: int = 245,
        source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
        host_clock: HostClock | None = None,
        signing_key: bytes | None = None,
        lockstep: bool = False,
    ) -> None:
        if signing_key is not None and (not isinstance(signing_key, bytes) or len(signing_key) != 32):
            n = len(signing_key) if isinstance(signing_key, bytes) else type(signing_key).__name__
            raise ValueError(f"signing_key: must be 32 bytes, got {n}")
        self.url = normalize_url(url)
        self.setpoint_rate_hz = setpoint_rate_hz
        self.source_system, self.source_component = source_system, source_component
        self.host: HostClock = host_clock or SystemClock()
        self._lock = threading.RLock()  # state
        self._cond = threading.Condition(self._lock)
        self._closed = threading.Event()
        self.lockstep = bool(lockstep)
        self.clock = VehicleClock(self.host, lockstep=self.lockstep)  # vehicle time
        self.inbox = Inbox(self.host)  # lockstep: received, not yet applied
        self._echoed = False  # lockstep: a TIMESYNC request (ts1 > 0) has been answered
        self.state = VehicleState()
        self._wire(tlog, signing_key)
        self._threads: list[threading.Thread] = []
        self._log_failure_reported = False
        self._connect_abort: str | None = None  # abort_connect's reason
        # Lockstep, after connect: called with the new vehicle time from the caller's thread
        # whenever an applied message advances it (a soak paces its junk by it).
        self.on_vehicle_time: Callable[[float], None] | None = None
        self._hook_t: float | None = None

    def _wire(self, tlog: str | Path | BinaryIO | None, signing_key: bytes | None) -> None:
        """The link and the parts on it: the setpoint stream, the commander and the receiver
        (lockstep: into the inbox, applied in vehicle-time order)."""
        self.link = Link(
            self.url,
            host=self.host,
            source_system=self.source_system,
            source_component=self.source_component,
            tlog=tlog,
            signing_key=signing_key,
        )
        self.stream = SetpointStream(
            rate_hz=self.setpoint_rate_hz,
            link=self.link,
            state=self.state,
            vclock=self.clock,
            host=self.host,
            lock=self._lock,
            closed=self._closed,
        )
        self.commander = Commander(
            link=self.link,
            state=self.state,
            vclock=self.clock,
            host=self.host,
            cond=self._cond,
            closed=self._closed,
            stream=self.stream,
            link_ok=lambda: self._snapshot().link_ok,
            wait_step=self._apply_next if self.lockstep else None,
        )
        on_message = self.inbox.put if self.lockstep else self._on_message
        self.receiver = Receiver(self.link, on_message, self._closed)

    # ------------------------------------------------------------------ views
    @property
    def autopilot(self) -> Autopilot:  # type: ignore[override]  # a read-only view of the base's attribute
        return self.state.autopilot

    @property
    def conn(self):
        return self.link.conn

    @property
    def target_system(self) -> int:
        return self.state.target_system

    @property
    def target_component(self) -> int:
        return self.state.target_component

    @property
    def statustext(self):
        return self.state.statustext

    @property
    def sessions(self) -> list[list[float]]:
        return self.stream.sessions

    @property
    def command_latency(self) -> list[dict]:
        return self.commander.command_latency

    @property
    def external_mode_change(self) -> tuple[float, str] | None:
        return self.commander.external_mode_change

    @property
    def rx_errors(self) -> int:
        return self.receiver.errors

    @property
    def last_rx_error(self) -> str:
        return self.receiver.last_error

    @property
    def rx_stats(self) -> dict[str, int]:
        """What the receiver took in: ``frames`` applied from the autopilot locked on,
        ``lost`` (frames its sequence numbers say never arrived), and the frames dropped as
        ``bad_frames`` (CRC, length, truncation), ``rejected_signature`` and
        ``unknown_msgid``."""
        with self._lock:
            out = {"frames": self.state.rx_frames, "lost": self.state.rx_lost}
        out.update(self.link.counters)
        return out

    @property
    def stream_errors(self) -> int:
        return self.stream.errors

    @property
    def last_stream_error(self) -> str:
        return self.stream.last_error

    # ------------------------------------------------------------------ link
    def open(self) -> int | None:
        """Open the link and start receiving (idempotent). Returns the local UDP port, so a
        caller can bind ``udpin:127.0.0.1:0`` and tell a simulator where to send."""
        if not self.link.is_open:
            self.link.open()
            self.receiver.start()
            self._threads.append(self.receiver.thread)
        return self.link.local_port()

    def connect(self, timeout_s: float = 10.0) -> None:
        if self.lockstep:
            self._connect_lockstep(timeout_s)
            return
        self.open()
        # udpout / tcp: the autopilot learns our address from our first frames.
        self._send_heartbeat()
        host, st = self.host, self.state
        deadline = host.monotonic() + timeout_s
        with self._cond:
            while st.hb_mono is None:
                self._check_abort()
                left = deadline - host.monotonic()
                if left <= 0:
                    raise ConnectTimeout(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f}s")
                self._cond.wait(min(left, 0.5))
                if st.hb_mono is None and not self.url.startswith("udpin"):
                    self._send_heartbeat()
            # Wait briefly for vehicle time, a position, and a measured vehicle/wall time
            # ratio (the stream's cadence depends on it). Streams still missing after a
            # moment are requested: ArduPilot sends nothing on a port whose SRx_ rates are
            # 0, which is common for a companion's serial port. Streams already flowing
            # are left at the autopilot's rates.
            w0 = host.monotonic()
            t_wait, t_ask = w0 + min(timeout_s, 5.0), w0 + min(timeout_s, 5.0) / 4
            asked = False
            while (
                self.clock.t_s is None or st.pos is None or not self.clock.measured
            ) and host.monotonic() < t_wait:
                if not asked and host.monotonic() >= t_ask:
                    asked = True
                    self.commander.request_missing_streams()
                self._cond.wait(0.02)
            if not asked:
                self.commander.request_missing_streams()
        self.commander.request_interval(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)
        self.stream.start()
        self._threads.append(self.stream.thread)

    def _connect_lockstep(self, timeout_s: float) -> None:
        """connect() in lockstep: apply messages until the heartbeat, vehicle time, a position
        and the first TIMESYNC answer (from then on the SITL applies what we send at fixed
        vehicle times); then ask for missing streams. No stream thread."""
        self.open()
        self._send_heartbeat()  # udpout / tcp: the SITL learns our address from it
        host, st = self.host, self.state
        w0 = host.monotonic()
        last_hb, resend = w0, not self.url.startswith("udpin")
        with self._cond:
            while st.hb_mono is None:
                self._check_abort()
                if host.monotonic() - w0 >= timeout_s:
                    raise ConnectTimeout(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f}s")
                self._apply_next(0.05)
                if st.hb_mono is None and resend and host.monotonic() - last_hb > 0.5:
                    last_hb = host.monotonic()
                    self._send_heartbeat()
            # In lockstep the SITL runs as fast as we echo: bound the wait for streams that
            # flow by default in vehicle time too (a fast SITL outran 5 s of wall time), ask
            # for what is missing, then wait as long again for it to arrive.
            wait_for_lockstep_streams(
                lambda: self.clock.t_s is not None and st.pos is not None and self._echoed,
                lambda: self.clock.t_s,
                lambda: self._echoed,
                self._apply_next,
                self.commander.request_missing_streams,
                host.monotonic,
                timeout_s,
            )
        self.commander.request_interval(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)

    def abort_connect(self, reason: str) -> None:
        """Make a connect() still waiting for the heartbeat (or a later one) raise
        ``ConnectTimeout(reason)`` at once, e.g. when the simulator it waits for has exited.
        Safe from any thread."""
        self._connect_abort = reason
        # Wake a waiting connect now; a lockstep connect holds the lock and polls every 50 ms.
        if self._cond.acquire(blocking=False):
            try:
                self._cond.notify_all()
            finally:
                self._cond.release()

    def _check_abort(self) -> None:
        if self._connect_abort is not None:
            raise ConnectTimeout(self._connect_abort)

    def close(self) -> None:
        self.stream.streaming = False
        self._closed.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.link.close()

    def _send_heartbeat(self) -> None:
        self.link.send_heartbeat()

    def _on_message(self, msg, mono: float) -> None:
        with self._cond:
            self._take(msg, mono)
            self._cond.notify_all()
        self.stream.send_if_due(mono, from_rx=True)

    def _take(self, msg, mono: float) -> None:
        """Apply one message (under the state lock) and answer what needs an answer."""
        taken = decode.apply(self.state, msg, mono, self.clock, self.source_system)
        # Logged after it is handled: a failing log must never cost a frame.
        self.link.log_received(msg)
        if taken:
            typ = msg.get_type()
            if typ == "HEARTBEAT":
                self.commander.on_heartbeat(mono)
            elif typ == "TIMESYNC" and msg.tc1 == 0:
                # A request: answer with our clock, echoing theirs (standard). In lockstep
                # it is answered when applied, so it echoes the time the pilot consumed.
                self.link.send(self.link.mav.timesync_send, max(1, self.host.monotonic_ns()), msg.ts1)
                if msg.ts1 > 0:
                    self._echoed = True

    # ------------------------------------------------------------------ lockstep
    def _apply_next(self, timeout_s: float = 0.01) -> bool:
        """Lockstep: apply the next received message (waiting up to ``timeout_s`` of host
        time for one), then send what its vehicle time makes due. False if none came."""
        if self.inbox.peek(timeout_s) is None:
            return False
        msg, mono = self.inbox.pop()
        with self._cond:
            self.clock.stall_s = 0.0
            self._take(msg, mono)
            t = self.clock.t_s if self._echoed else None
            if t is not None:
                self.stream.tick_vehicle_time(t)
        if t is not None and t != self._hook_t and self.on_vehicle_time is not None:
            self._hook_t = t
            self.on_vehicle_time(t)
        return True

    def _wait_lockstep(self, t_s: float, timeout_s: float) -> None:
        """wait_until in lockstep: apply messages until vehicle time reaches ``t_s`` and the
        rest of that step (everything stamped no later); hold the first message stamped
        later. A link silent for ``timeout_s`` of host time ends the wait, stalled."""
        wait_lockstep_step(
            t_s,
            timeout_s,
            stopped=lambda: self._closed.is_set() or self._log_failure_pending(),
            inbox=self.inbox,
            message_of=lambda item: item[0],
            state=self.state,
            clock=self.clock,
            cond=self._cond,
            apply_next=self._apply_next,
            monotonic=self.host.monotonic,
        )

    # ------------------------------------------------------------------ telemetry
    def _snapshot(self) -> Telemetry:
        with self._lock:
            return decode.snapshot(self.state, self.clock, self.host.monotonic())

    def _log_failure_pending(self) -> bool:
        return self.link.log_error is not None and not self._log_failure_reported

    def _raise_log_failure(self) -> None:
        """Raise LogWriteFailed once, on the first call after the tlog stopped."""
        if self._log_failure_pending():
            self._log_failure_reported = True
            err = self.link.log_error
            assert err is not None  # _log_failure_pending
            raise LogWriteFailed(
                f"flight log {self.link.log_name}: {err.strerror or err}; logging stopped (reception goes on)"
            )

    def telemetry(self) -> Telemetry:
        """The newest snapshot. Raises LogWriteFailed once after the tlog failed."""
        self._raise_log_failure()
        return self._snapshot()

    def odour_peak_since(self, t_s: float) -> float | None:
        with self._lock:
            return decode.odour_peak_since(self.state, t_s)

    def wait_until(self, t_s: float, timeout_s: float) -> Telemetry:
        """As :meth:`Vehicle.wait_until`; raises LogWriteFailed once after the tlog failed
        (at once if it failed during the wait)."""
        self._raise_log_failure()
        if self.lockstep:
            self._wait_lockstep(t_s, timeout_s)
            return self.telemetry()
        w0 = self.host.monotonic()
        with self._cond:
            reboots = self.clock.reboots
            while not self._closed.is_set() and not self._log_failure_pending():
                if self.clock.t_s is not None and self.clock.t_s >= t_s - 1e-6:
                    break
                if self.clock.reboots != reboots:
                    break  # vehicle time went back: t_s is on the old clock
                # Silence counts from the call at the earliest (as FakeVehicle does): on a
                # link that is already silent, every call still waits its timeout instead
                # of returning at once (the link-lost loop would spin a core).
                last = max(self.state.last_rx_mono or self.state.hb_mono or w0, w0)
                silent_s = (self.host.monotonic() - last) * self.clock.ratio
                if silent_s >= timeout_s:
                    break
                self._cond.wait(0.02)
        return self.telemetry()

    # ------------------------------------------------------------------ commands
    def _command(self, name: str, command: int, *params: float, retries: int = 2) -> None:
        self.commander.command(name, command, *params, retries=retries)

    def arm(self) -> None:
        self.commander.arm()

    def takeoff(self, altitude_m: float) -> None:
        self.commander.takeoff(altitude_m)

    def start_offboard(self) -> None:
        self.commander.start_offboard()

    def set_velocity(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        self.stream.set(north_m_s, east_m_s, down_m_s)

    def stop_commanding(self) -> None:
        self.commander.stop_commanding()

    def hold(self) -> None:
        self.commander.hold()

    def land(self) -> None:
        self.commander.land()

    def return_to_launch(self) -> None:
        self.commander.return_to_launch()

    # ------------------------------------------------------------------ stats
    def stream_stats(self) -> dict:
        """Setpoint rate in vehicle time over the stream sessions (mean, worst 1-s window,
        longest gap), and the command round-trip latencies (wall and vehicle time)."""
        return stream_stats(self.stream.sessions, self.commander.command_latency)
