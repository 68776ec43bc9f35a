"""``MavsdkVehicle``: the :class:`Vehicle` for PX4 and ArduPilot through MAVSDK 4.x (the
``mavsdk`` Python binding around libmavsdk, no gRPC server).

What goes through which part of MAVSDK:

* commands: ``Action`` (arm, take-off at ``set_takeoff_altitude``, hold, land, return to
  launch; MAVSDK picks the flavour's sequence: on ArduPilot its take-off switches to GUIDED
  first, its hold is BRAKE) and ``Offboard`` (``set_velocity_ned`` / ``start``: PX4 OFFBOARD,
  ArduPilot GUIDED). Each is confirmed, as the pymavlink backend does, by the autopilot's
  heartbeat showing the mode (vehicle time), so a later different mode is somebody else's;
* telemetry: ``MavlinkDirect`` (every received message as JSON), decoded by the pymavlink
  backend's own pure decoder (:mod:`plume_pilot.vehicle.mavlink.decode`), because MAVSDK's
  ``Telemetry`` structs carry no vehicle time stamp: position and velocity from
  LOCAL_POSITION_NED, the wind from WIND_COV (PX4) or WIND (ArduPilot; ``Telemetry.wind``
  reads only WIND_COV), the odour from NAMED_VALUE_FLOAT "ODOR", modes and armed from the
  heartbeat, vehicle time from ``time_boot_ms``. The runner's failsafes (wind missing or
  stale -> hold, link lost, mode changed) therefore see the same snapshot on both backends;
* arming: MAVSDK's ``Telemetry.health().is_armable`` is checked before arming (PX4), beside
  the SYS_STATUS pre-arm bit the snapshot reports.

The setpoint is re-sent at ``setpoint_rate_hz`` of *vehicle* time by this backend's stream
thread (MAVSDK's own re-send runs at a fixed wall rate, which a SITL at 10x turns into 2 Hz of
vehicle time). ``stop_commanding`` destroys the ``Offboard`` plugin, which stops MAVSDK's
re-send without the mode change ``Offboard.stop()`` makes (it switches to Hold): the pilot
never fights for control. ``lockstep=True`` (``plume-pilot sitl --lockstep`` only) puts
libmavsdk behind the raw link's gate, the caller's thread moving the flight on, so a seeded
flight repeats: see :mod:`plume_pilot.vehicle.mavsdk.lockstep`.

With ``tlog``, libmavsdk gets a ``raw://`` connection and this backend owns the socket
(:mod:`plume_pilot.vehicle.mavsdk.raw_link`), writing every valid frame received and every
frame sent to the tlog as the pymavlink backend does.
"""

from __future__ import annotations

import json
import math
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO, TextIO

from plume_common.connection import normalize_url
from plume_pilot.vehicle.base import (
    Autopilot,
    CommandRejected,
    ConnectTimeout,
    LinkLost,
    LogWriteFailed,
    Mode,
    Telemetry,
    Vehicle,
)
from plume_pilot.vehicle.mavlink import decode
from plume_pilot.vehicle.mavlink.clock import HostClock, SystemClock, VehicleClock
from plume_pilot.vehicle.mavlink.decode import VehicleState, mavlink
from plume_pilot.vehicle.mavlink.stream import stream_stats
from plume_pilot.vehicle.mavsdk.lockstep import LockstepPump
from plume_pilot.vehicle.mavsdk.log import MavsdkLog
from plume_pilot.vehicle.mavsdk.messages import DirectMessage, mavsdk_url
from plume_pilot.vehicle.mavsdk.raw_link import RAW_URL, RawLink

_CONFIRM_S = 2.5  # vehicle seconds for a mode / armed flag to show in the heartbeat
_WALL_BACKSTOP_S = 5.0  # a frozen link must not hang the pilot


def import_mavsdk():
    """The ``mavsdk`` package (4.x), or an ImportError that says how to install it."""
    try:
        import mavsdk
    except ImportError as e:
        raise ImportError(
            "the MAVSDK backend needs the mavsdk package 4.x (pip install 'plume-pilot[mavsdk]')"
        ) from e
    if not mavsdk.__version__.startswith("4."):
        raise ImportError(f"the MAVSDK backend needs mavsdk 4.x, found {mavsdk.__version__}")
    return mavsdk


class MavsdkVehicle(Vehicle):
    """A PX4 or ArduPilot vehicle through MAVSDK. ``url`` in either form ``fly --connect``
    takes; a listening port must be given (not 0). ``host_clock``: the computer's clock.
    ``log_path``: libmavsdk's own log lines go to this file, only its warnings and errors
    to ``log_echo`` (default: libmavsdk prints them all to stderr). ``tlog`` (a path, or a
    binary file object): every frame received and sent, as the pymavlink backend writes it;
    a failure to write it is raised once as LogWriteFailed from the next telemetry() /
    wait_until(). ``lockstep``: against ``plume-pilot sitl --lockstep`` (the raw link is then
    always used, with or without a tlog)."""

    def __init__(
        self,
        url: str = "udpin:0.0.0.0:14540",
        *,
        setpoint_rate_hz: float = 25.0,
        host_clock: HostClock | None = None,
        log_path: Path | None = None,
        log_echo: TextIO | None = sys.stderr,
        tlog: str | Path | BinaryIO | None = None,
        lockstep: bool = False,
    ) -> None:
        self.mavsdk = import_mavsdk()
        # libmavsdk's own log lines: to log_path (warnings and errors also to log_echo).
        self._log = MavsdkLog(self.mavsdk, log_path, echo=log_echo) if log_path is not None else None
        self.url = normalize_url(url)
        self.sdk_url = mavsdk_url(url)
        self.setpoint_rate_hz = float(setpoint_rate_hz)
        self.host: HostClock = host_clock or SystemClock()
        # With a tlog, the socket is this backend's and libmavsdk is on raw:// (``link``, as
        # the pymavlink backend's: flight.py reports its log_error).
        self.lockstep = bool(lockstep)
        raw = tlog is not None or self.lockstep
        self.link = RawLink(self.url, self.host, tlog, lockstep=self.lockstep) if raw else None
        self.pump = LockstepPump(self) if self.lockstep else None
        self._log_failure_reported = False
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._closed = threading.Event()
        self.clock = VehicleClock(self.host, lockstep=self.lockstep)
        self.state = VehicleState()
        self.rx_errors = 0
        self.last_rx_error = ""
        self.stream_errors = 0
        self.last_stream_error = ""
        self.sessions: list[list[float]] = []
        self.command_latency: list[dict] = []
        self.external_mode_change: tuple[float, str] | None = None
        self.source_system, self.source_component = 0, 0  # MAVSDK's, once connecting
        # MAVSDK's objects (the binding is untyped: Any), None until connect().
        self._sdk: Any = None
        self._system: Any = None
        self._direct: Any = None
        self._action: Any = None
        self._telemetry: Any = None
        self._offboard: Any = None
        self._sub: Any = None
        self._yaw_deg = 0.0
        self._yaw_now: float | None = None  # heading from ATTITUDE, deg
        self._setpoint = (0.0, 0.0, 0.0)
        self._streaming = False
        self._in_control = False
        self._mode_request: Mode | None = None
        self._drop_offboard = False
        self._connect_abort: str | None = None
        self._thread: threading.Thread | None = None

    @property
    def autopilot(self) -> Autopilot:  # type: ignore[override]  # a read-only view of the base's attribute
        return self.state.autopilot

    @property
    def statustext(self):
        return self.state.statustext

    # ------------------------------------------------------------------ link
    def connect(self, timeout_s: float = 10.0) -> None:
        m = self.mavsdk
        host = self.host
        w0 = host.monotonic()
        config = m.Configuration.create_with_component_type(m.ComponentType.COMPANION_COMPUTER)
        # MAVSDK's companion identity (it shares the autopilot's system id, as companions do).
        self.source_system, self.source_component = config.system_id, config.component_id
        if self._log is not None:
            self._log.open()
        if self.link is not None:
            self.link.open()
            self.link.set_source(config.system_id, config.component_id)
        self._sdk = m.Mavsdk(config)
        res = self._sdk.add_any_connection(self.sdk_url if self.link is None else RAW_URL)
        if res != m.ConnectionResult.SUCCESS:
            raise ConnectTimeout(f"MAVSDK could not open {self.sdk_url}: {res.name}")
        if self.link is not None:
            self.link.start(self._sdk)
        while self._system is None:
            if self._connect_abort is not None:
                raise ConnectTimeout(self._connect_abort)
            left = timeout_s - (host.monotonic() - w0)
            if left <= 0:
                raise ConnectTimeout(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f}s (MAVSDK)")
            if self.pump is not None:
                self.pump.apply_next(0.05)  # libmavsdk sees only the frames we release
                # Discovered on the first heartbeat released, not whenever its thread gets to it.
                self._system = self._sdk.first_autopilot(min(left, 3.0) if self.state.hb_mono else 0.0)
            else:
                self._system = self._sdk.first_autopilot(min(left, 0.5))
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry as SdkTelemetry

        self._action = Action(self._system)
        self._telemetry = SdkTelemetry(self._system)
        self._direct = MavlinkDirect(self._system)
        if self.pump is not None:
            self.pump.connect_tail(timeout_s)
            return
        self._sub = self._direct.subscribe_message("", self._on_direct)
        # As the pymavlink backend: wait briefly for vehicle time, a position and the
        # vehicle/host rate, and ask for what is still missing (ArduPilot sends nothing on a
        # port whose SRx_ rates are 0).
        t_wait = host.monotonic() + min(timeout_s, 5.0)
        t_ask = host.monotonic() + min(timeout_s, 5.0) / 4
        asked = False
        with self._cond:
            while host.monotonic() < t_wait and (
                self.state.hb_mono is None
                or self.clock.t_s is None
                or self.state.pos is None
                or not self.clock.measured
            ):
                if not asked and host.monotonic() >= t_ask:
                    asked = True
                    self._request_missing_streams()
                self._cond.wait(0.02)
            if self.state.hb_mono is None:
                raise ConnectTimeout(
                    f"MAVSDK found an autopilot on {self.url} but no heartbeat reached the pilot"
                )
        if not asked:
            self._request_missing_streams()
        self._thread = threading.Thread(target=self._stream_loop, name="mavsdk-setpoints", daemon=True)
        self._thread.start()

    def abort_connect(self, reason: str) -> None:
        """Make a waiting connect() raise ``ConnectTimeout(reason)`` within 0.5 s."""
        self._connect_abort = reason

    def _request_missing_streams(self) -> None:
        # ATTITUDE too: the heading the offboard setpoints hold.
        for msg_id, rate_hz in decode.missing_streams(self.state, extra=(("ATTITUDE", 5.0),)):
            self._command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def _command_long(self, command: int, *params: float) -> None:
        """A COMMAND_LONG through MavlinkDirect, its ack not waited for."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        fields: dict[str, float] = {
            "target_system": self.state.target_system,
            "target_component": self.state.target_component,
        }
        fields.update({"command": command, "confirmation": 0})
        fields.update({f"param{i + 1}": v for i, v in enumerate(p)})
        msg = MavlinkMessage(
            "COMMAND_LONG",
            self.source_system,
            self.source_component,
            self.state.target_system,
            self.state.target_component,
        )
        msg.fields_json = json.dumps(fields)
        if self.pump is not None:
            self.pump.send_request(lambda: self._direct.send_command_async(msg, lambda *a: None))
        else:
            self._direct.send_command_async(msg, lambda *a: None)

    def _on_direct(self, raw, _user_data=None) -> None:
        """MAVSDK's callback thread: decode one message under the state lock."""
        mono = self.host.monotonic()
        try:
            msg = DirectMessage.from_direct(raw)
        except ValueError as e:
            self.rx_errors += 1
            self.last_rx_error = str(e)
            return
        with self._cond:
            self._take(msg, mono)
            self._cond.notify_all()

    def _take(self, msg: Any, mono: float) -> bool:
        """Apply one message (under the state lock); False if the decoder ignored it."""
        if not decode.apply(self.state, msg, mono, self.clock, self.source_system):
            return False
        typ = msg.get_type()
        if typ == "HEARTBEAT":
            self._on_heartbeat(mono)
        elif typ == "ATTITUDE" and math.isfinite(getattr(msg, "yaw", math.nan)):
            self._yaw_now = math.degrees(msg.yaw)
        return True

    def _on_heartbeat(self, mono: float) -> None:
        mode, name = self.state.mode, self.state.mode_name
        if self._mode_request is not None and mode is self._mode_request:
            self._mode_request = None
        if self._in_control and mode is not Mode.OFFBOARD and self._mode_request is None:
            # Someone else took control: stop at once, never fight for it.
            self._in_control = False
            self._streaming = False
            self._drop_offboard = True
            self.external_mode_change = (self.clock.now(mono), name)

    def close(self) -> None:
        self._streaming = False
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.link is not None:
            self.link.stop_receiving()  # no bytes into a libmavsdk being destroyed
        if self._sdk is not None:
            self._sdk.destroy()  # plugins and subscriptions first (Mavsdk.destroy's order)
            self._sdk = None
        if self.link is not None:
            self.link.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    # ------------------------------------------------------------------ telemetry
    def _raise_log_failure(self) -> None:
        """Raise LogWriteFailed once, on the first call after the tlog stopped."""
        err = None if self.link is None else self.link.log_error
        if err is not None and not self._log_failure_reported:
            self._log_failure_reported = True
            name = self.link.log_name if self.link is not None else ""
            raise LogWriteFailed(
                f"flight log {name}: {err.strerror or err}; logging stopped (reception goes on)"
            )

    def telemetry(self) -> Telemetry:
        """The newest snapshot. Raises LogWriteFailed once after the tlog failed."""
        self._raise_log_failure()
        with self._lock:
            return decode.snapshot(self.state, self.clock, self.host.monotonic())

    def odour_peak_since(self, t_s: float) -> float | None:
        with self._lock:
            return decode.odour_peak_since(self.state, t_s)

    def wait_until(self, t_s: float, timeout_s: float) -> Telemetry:
        self._raise_log_failure()
        if self.pump is not None:
            self.pump.wait(t_s, timeout_s)
            return self.telemetry()
        w0 = self.host.monotonic()
        with self._cond:
            reboots = self.clock.reboots
            while not self._closed.is_set():
                if self.clock.t_s is not None and self.clock.t_s >= t_s - 1e-6:
                    break
                if self.clock.reboots != reboots:
                    break
                last = max(self.state.last_rx_mono or self.state.hb_mono or w0, w0)
                if (self.host.monotonic() - last) * self.clock.ratio >= timeout_s:
                    break
                self._cond.wait(0.02)
        return self.telemetry()

    # ------------------------------------------------------------------ setpoints
    def _stream_loop(self) -> None:
        period = 1.0 / self.setpoint_rate_hz
        last = -math.inf
        while not self._closed.is_set():
            try:
                with self._cond:
                    drop, self._drop_offboard = self._drop_offboard, False
                    now = self.clock.now()
                    due = self._streaming and now - last >= period
                    sp, yaw = self._setpoint, self._yaw_deg
                    if due:
                        last = now
                        if self.sessions:
                            self.sessions[-1].append(now)
                if drop:
                    self._destroy_offboard()
                if due:
                    from mavsdk.plugins.offboard import VelocityNedYaw

                    self._ensure_offboard().set_velocity_ned(VelocityNedYaw(sp[0], sp[1], sp[2], yaw))
            except Exception as e:  # keep streaming whatever happens (a dropped link...)
                self.stream_errors += 1
                self.last_stream_error = repr(e)
            self._closed.wait(min(0.02, max(0.001, period / max(self.clock.ratio, 1e-3) / 4)))

    def _ensure_offboard(self):
        with self._lock:
            if self._offboard is None:
                from mavsdk.plugins.offboard import Offboard

                self._offboard = Offboard(self._system)
            return self._offboard

    def _destroy_offboard(self) -> None:
        with self._lock:
            off, self._offboard = self._offboard, None
        if off is not None:
            off.destroy()  # its deinit stops MAVSDK's re-send; no mode change

    def set_velocity(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        with self._lock:
            self._setpoint = (float(north_m_s), float(east_m_s), float(down_m_s))

    # ------------------------------------------------------------------ commands
    def _action_call(self, name: str, fn: Callable[[], object]) -> None:
        """One MAVSDK Action call; its error as CommandRejected (LinkLost on a dead link)."""
        vt0, w0 = self.clock.now(), self.host.monotonic()
        try:
            if self.pump is not None:
                self.pump.call(fn)
            else:
                fn()
        except self.mavsdk.MavsdkError as e:
            result = getattr(getattr(e, "result", None), "name", None) or str(e)
            if result in ("NO_SYSTEM", "CONNECTION_ERROR") or not self.telemetry().link_ok:
                raise LinkLost(f"{name}: {result}, link lost") from None
            raise CommandRejected(name, result) from None
        self.command_latency.append(
            {"command": name, "wall_s": self.host.monotonic() - w0, "vehicle_s": self.clock.now() - vt0}
        )

    def _wait_for(self, done: Callable[[], bool], vehicle_s: float = _CONFIRM_S) -> bool:
        if self.pump is not None:
            return self.pump.wait_for(done, vehicle_s)
        with self._cond:
            t0, w0 = self.clock.now(), self.host.monotonic()
            while (
                not done()
                and self.clock.now() - t0 < vehicle_s
                and self.host.monotonic() - w0 < _WALL_BACKSTOP_S
            ):
                self._cond.wait(0.01)
            return done()

    def _confirm_mode(self, name: str, mode: Mode) -> None:
        ok = self._wait_for(lambda: self.state.mode is mode)
        with self._lock:
            self._mode_request = None
            if not ok:
                raise CommandRejected(name, f"accepted but mode is {self.state.mode_name}")

    def arm(self) -> None:
        armable = self._telemetry.health
        if self.pump is not None:  # libmavsdk's thread may not have taken what was released
            armable = lambda: self.pump.settled(self._telemetry.health)  # noqa: E731
        if self.state.autopilot is Autopilot.PX4 and not armable().is_armable:
            raise CommandRejected("arm", "MAVSDK health: not armable")
        self._action_call("arm", self._action.arm)
        if not self._wait_for(lambda: self.state.armed):
            raise CommandRejected("arm", "accepted but the vehicle does not report armed")

    def takeoff(self, altitude_m: float) -> None:
        self._action_call(
            "set takeoff altitude", lambda: self._action.set_takeoff_altitude(float(altitude_m))
        )
        self._action_call("takeoff", self._action.takeoff)

    def start_offboard(self) -> None:
        with self._cond:
            yaw = self._yaw_now
            self._yaw_deg = 0.0 if yaw is None else yaw  # hold the heading the vehicle has
            if not self._streaming:
                self._streaming = True
                self.sessions.append([])
            self._mode_request = Mode.OFFBOARD
        if self.state.mode is not Mode.OFFBOARD:
            # PX4 accepts OFFBOARD once setpoints arrive (offboardCheck.cpp): stream first.
            self._wait_for(
                lambda: bool(self.sessions[-1]) and self.clock.now() - self.sessions[-1][0] >= 0.5, 2.0
            )
            try:
                self._action_call("set mode OFFBOARD", self._ensure_offboard().start)
                self._confirm_mode("set mode OFFBOARD", Mode.OFFBOARD)
            except Exception:
                self.stop_commanding()
                raise
        with self._lock:
            self._mode_request = None
            self._in_control = True
            self.external_mode_change = None

    def stop_commanding(self) -> None:
        with self._lock:
            self._streaming = False
            self._in_control = False
            self._mode_request = None
            self._drop_offboard = True

    def _mode_action(self, name: str, mode: Mode, fn: Callable[[], object]) -> None:
        with self._lock:
            self._in_control = False
            self._mode_request = mode
        try:
            self._action_call(name, fn)
            self._confirm_mode(name, mode)
        finally:
            self.stop_commanding()

    def hold(self) -> None:
        self._mode_action("set mode HOLD", Mode.HOLD, self._action.hold)

    def land(self) -> None:
        self._mode_action("land", Mode.LAND, self._action.land)

    def return_to_launch(self) -> None:
        self._mode_action("rtl", Mode.RTL, self._action.return_to_launch)

    # ------------------------------------------------------------------ stats
    def stream_stats(self) -> dict:
        """As the pymavlink backend's: setpoint rate in vehicle time over the stream
        sessions, and the command round trips (MAVSDK Action calls)."""
        return stream_stats(self.sessions, self.command_latency)
