"""pymavlink backend for PX4 and ArduPilot.

One receiver thread parses everything the autopilot sends (and writes the ``.tlog``); one
stream thread owns the setpoint stream. The stream runs on *vehicle* time: the newest
``time_boot_ms`` seen, extrapolated between messages with the measured ratio of vehicle to
wall time, so a SITL running 20x faster than real time still gets >= 10 setpoints per
vehicle second, and every setpoint is stamped with the newest vehicle time seen.

Autopilot differences hidden here:
* modes: PX4 custom_mode = main << 16 | sub << 24; ArduPilot Copter mode numbers;
* take-off: PX4 arm, then NAV_TAKEOFF with an AMSL altitude; ArduPilot GUIDED, arm, then
  NAV_TAKEOFF with a relative altitude;
* offboard: PX4 needs the setpoint stream running before OFFBOARD is accepted;
  ArduPilot GUIDED accepts velocity setpoints at once;
* wind: PX4 WIND_COV (wind_x north, wind_y east, where the air goes TO); ArduPilot WIND
  (direction it comes FROM, deg): converted to an air-velocity vector N, E.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections import deque
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from plume_pilot.vehicle.base import (  # noqa: E402
    Autopilot,
    CommandRejected,
    ConnectTimeout,
    LandedState,
    LinkLost,
    Mode,
    Telemetry,
    Vehicle,
)

mavlink = mavutil.mavlink

# PX4 main / sub modes (px4_custom_mode.h).
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW"}
PX4_MODES = {  # neutral mode -> (main, sub)
    Mode.OFFBOARD: (6, 0), Mode.HOLD: (4, 3), Mode.TAKEOFF: (4, 2), Mode.LAND: (4, 6),
    Mode.RTL: (4, 5), Mode.MISSION: (4, 4), Mode.MANUAL: (3, 0),
}
COPTER = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
          7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS"}
COPTER_NEUTRAL = {"GUIDED": Mode.OFFBOARD, "LOITER": Mode.HOLD, "BRAKE": Mode.HOLD, "LAND": Mode.LAND,
                  "RTL": Mode.RTL, "AUTO": Mode.MISSION}
COPTER_MODES = {Mode.OFFBOARD: 4, Mode.HOLD: 5, Mode.LAND: 9, Mode.RTL: 6, Mode.MISSION: 3}

LANDED = {0: LandedState.UNDEFINED, 1: LandedState.ON_GROUND, 2: LandedState.IN_AIR,
          3: LandedState.TAKEOFF, 4: LandedState.LANDING}

# Velocity-only setpoint: ignore position, acceleration, yaw, yaw rate.
VELOCITY_ONLY_MASK = 0b0000_1101_1100_0111

_RESULTS = {getattr(mavlink, n): n[len("MAV_RESULT_"):] for n in dir(mavlink)
            if n.startswith("MAV_RESULT_") and not n.endswith("ENUM_END")}
_ACK_TIMEOUT_S = 1.5          # vehicle time per attempt
_ACK_WALL_BACKSTOP_S = 5.0    # a frozen link must not hang the pilot


def px4_mode(custom_mode: int) -> tuple[Mode, str]:
    """Decode PX4's custom_mode into (neutral mode, PX4 name)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN.get(main, f"MAIN{main}")
    if main == 4:
        name = f"AUTO.{PX4_AUTO_SUB.get(sub, sub)}"
    for mode, (mm, ss) in PX4_MODES.items():
        if mm == main and (main != 4 or ss == sub):
            if mode is Mode.MANUAL:
                break
            return mode, name
    return (Mode.MANUAL if main in (1, 2, 3, 5, 7) else Mode.UNKNOWN), name


def copter_mode(custom_mode: int) -> tuple[Mode, str]:
    name = COPTER.get(custom_mode, f"MODE{custom_mode}")
    return COPTER_NEUTRAL.get(name, Mode.MANUAL if name in ("STABILIZE", "ACRO", "ALT_HOLD", "POSHOLD")
                              else Mode.UNKNOWN), name


def wind_from_ardupilot(direction_deg: float, speed_m_s: float) -> tuple[float, float]:
    """ArduPilot WIND: ``direction`` is where the wind comes FROM (compass deg). Returns the
    air velocity (where it goes TO), north and east, m/s."""
    r = math.radians(direction_deg)
    return (-speed_m_s * math.cos(r), -speed_m_s * math.sin(r))


def normalize_url(url: str) -> str:
    """Accept pymavlink (``udpin:0.0.0.0:14540``) and MAVSDK (``udpin://0.0.0.0:14540``,
    ``udp://:14540``, ``serial:///dev/ttyUSB0:57600``) connection strings; return pymavlink's."""
    u = url.strip()
    if "://" in u:
        scheme, rest = u.split("://", 1)
        scheme = scheme.lower()
        if scheme == "serial":
            return rest  # /dev/ttyUSB0:57600: device and baud are split in open()
        if scheme not in ("udp", "udpin", "udpout", "tcp", "tcpin"):
            raise ValueError(f"unsupported connection string {url!r}")
        host, _, port = rest.rpartition(":")
        # MAVSDK's udp://[host]:port listens.
        u = f"{'udpin' if scheme == 'udp' else scheme}:{host or '0.0.0.0'}:{port}"
    scheme, _, rest = u.partition(":")
    if scheme.lower() in ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin"):
        port = rest.rpartition(":")[2]
        if not (port.isdigit() and int(port) <= 65535):
            raise ValueError(f"connection string {url!r}: port must be a number 0-65535, got {port!r}")
    return u


class _Clock:
    """Vehicle time from received stamps, extrapolated with the vehicle/wall rate ratio."""

    def __init__(self) -> None:
        self.t_s: float | None = None
        self.mono: float = 0.0
        self.ratio = 1.0
        self.measured = False
        self.reboots = 0
        self._hist: deque[tuple[float, float]] = deque()

    def update(self, t_s: float, mono: float) -> None:
        if self.t_s is not None and t_s < self.t_s - 5.0:
            # Autopilot rebooted (or time_boot_ms wrapped): start over.
            self._hist.clear()
            self.reboots += 1
        elif self.t_s is not None and t_s <= self.t_s:
            return
        self.t_s, self.mono = t_s, mono
        self._hist.append((mono, t_s))
        while len(self._hist) > 2 and mono - self._hist[0][0] > 0.6:
            self._hist.popleft()
        m0, t0 = self._hist[0]
        if mono - m0 > 0.2 and t_s > t0:
            self.ratio = min(200.0, max(0.2, (t_s - t0) / (mono - m0)))
            self.measured = True

    def now(self, mono: float | None = None) -> float:
        if self.t_s is None:
            return 0.0
        mono = time.monotonic() if mono is None else mono
        return self.t_s + (mono - self.mono) * self.ratio


class MavlinkVehicle(Vehicle):
    """A PX4 or ArduPilot vehicle over MAVLink (pymavlink).

    ``tlog`` (path) records every frame received and sent, timestamped, in the standard
    telemetry-log format that pymavlink / MAVProxy / mavlogdump read.
    """

    def __init__(self, url: str = "udpin:0.0.0.0:14540", *, tlog: str | Path | None = None,
                 setpoint_rate_hz: float = 25.0, source_system: int = 245,
                 source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        self.url = normalize_url(url)
        self.setpoint_rate_hz = setpoint_rate_hz
        self.source_system, self.source_component = source_system, source_component
        self.autopilot = Autopilot.PX4
        self._tlog_path = tlog
        self._tlog = None
        self.conn = None
        self._lock = threading.RLock()        # state
        self._tx = threading.Lock()           # writes and tlog
        self._cond = threading.Condition(self._lock)
        self._closed = threading.Event()
        self.clock = _Clock()
        self.target_system = 1
        self.target_component = 1
        self._hb_mono: float | None = None
        self._last_rx_mono: float | None = None
        self._mode, self._mode_name = Mode.UNKNOWN, "UNKNOWN"
        self._armed = False
        self._landed = LandedState.UNDEFINED
        self._pos = None
        self._vel = None
        self._pos_t: float | None = None
        self._battery = None
        self._wind = None
        self._wind_t = None
        self._odour = None
        self._odour_t = None
        self._odour_hist: deque[tuple[float, float]] = deque(maxlen=400)
        self._home_amsl_m: float | None = None
        self._amsl_m: float | None = None
        self._rel_alt_m: float | None = None
        self._acks: dict[int, tuple[int, float]] = {}
        self._seen: set[str] = set()          # message types received from the autopilot
        self._ready = True                    # SYS_STATUS pre-arm check (True if not reported)
        self.statustext: deque[tuple[float, str]] = deque(maxlen=200)
        # Setpoint stream.
        self._streaming = False
        self._setpoint = (0.0, 0.0, 0.0)
        self._last_sp_mono = -math.inf
        self._last_sp_stamp = -math.inf
        self._in_control = False
        self._mode_request: tuple[Mode, float] | None = None
        # Vehicle times of the setpoints sent, one list per continuous stream session.
        self.sessions: list[list[float]] = []
        self.command_latency: list[dict] = []
        self.external_mode_change: tuple[float, str] | None = None
        self._threads: list[threading.Thread] = []
        self.rx_errors = self.stream_errors = 0
        self.last_rx_error = self.last_stream_error = ""

    # ------------------------------------------------------------------ link
    def open(self) -> int | None:
        """Open the link and start receiving (idempotent). Returns the local UDP port, so a
        caller can bind ``udpin:127.0.0.1:0`` and tell a simulator where to send."""
        if self.conn is None:
            url = self.url
            kwargs = {}
            if url.startswith("/dev/") or url.upper().startswith("COM"):
                dev, _, baud = url.partition(":")
                url, kwargs = dev, {"baud": int(baud or 57600)}
            try:
                self.conn = mavutil.mavlink_connection(
                    url, source_system=self.source_system, source_component=self.source_component,
                    dialect="ardupilotmega", **kwargs)
            except Exception as e:  # socket errors, bad device
                raise ConnectTimeout(f"cannot open {self.url}: {e}") from None
            self.conn.mav.set_send_callback(self._on_send)
            if self._tlog_path is not None:
                self._tlog = open(self._tlog_path, "wb")
            rx = threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True)
            rx.start()
            self._threads.append(rx)
        port = getattr(self.conn, "port", None)
        try:
            return int(port.getsockname()[1])
        except (AttributeError, OSError, TypeError, IndexError):
            return None

    def connect(self, timeout_s: float = 10.0) -> None:
        self.open()
        # udpout / tcp: the autopilot learns our address from our first frames.
        self._send_heartbeat()
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._hb_mono is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ConnectTimeout(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f}s")
                self._cond.wait(min(left, 0.5))
                if self._hb_mono is None and not self.url.startswith("udpin"):
                    self._send_heartbeat()
            # Wait briefly for vehicle time, a position, and a measured vehicle/wall time
            # ratio (the stream's cadence depends on it). Streams still missing after a
            # moment are requested: ArduPilot sends nothing on a port whose SRx_ rates are
            # 0, which is common for a companion's serial port. Streams already flowing
            # are left at the autopilot's rates.
            w0 = time.monotonic()
            t_wait, t_ask = w0 + min(timeout_s, 5.0), w0 + min(timeout_s, 5.0) / 4
            asked = False
            while (self.clock.t_s is None or self._pos is None or not self.clock.measured) \
                    and time.monotonic() < t_wait:
                if not asked and time.monotonic() >= t_ask:
                    asked = True
                    self._request_missing_streams()
                self._cond.wait(0.02)
            if not asked:
                self._request_missing_streams()
        self._request_interval(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)
        tx = threading.Thread(target=self._stream_loop, name="setpoint-stream", daemon=True)
        tx.start()
        self._threads.append(tx)

    def close(self) -> None:
        self._streaming = False
        self._closed.set()
        for t in self._threads:
            t.join(timeout=2.0)
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
        with self._tx:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    def _on_send(self, msg, *args, **kwargs) -> None:
        # Called by pymavlink after packing, under self._tx (all sends take it).
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())

    def _send(self, fn, *args) -> None:
        with self._tx:
            try:
                fn(*args)
            except OSError:
                pass  # link down (e.g. nobody listening yet); the heartbeat watchdog reports it

    def _send_heartbeat(self) -> None:
        self._send(self.conn.mav.heartbeat_send, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                   mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)

    def _rx_loop(self) -> None:
        while not self._closed.is_set():
            try:
                self._rx_once()
            except Exception as e:  # never let one odd frame kill the receiver
                self.rx_errors += 1
                self.last_rx_error = repr(e)
                time.sleep(0.001)

    def _rx_once(self) -> None:
        while not self._closed.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, struct.error, ValueError):
                time.sleep(0.01)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            mono = time.monotonic()
            with self._tx:
                if self._tlog is not None:
                    self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
            with self._cond:
                self._handle(msg, mono)
                self._cond.notify_all()
            self._send_setpoint_if_due(mono, from_rx=True)

    def _handle(self, msg, mono: float) -> None:
        typ = msg.get_type()
        src = msg.get_srcSystem()
        if typ == "HEARTBEAT":
            if msg.autopilot not in (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
                return  # a GCS or another companion
            if self._hb_mono is None:
                self.target_system, self.target_component = src, msg.get_srcComponent()
            elif src != self.target_system:
                return
            self.autopilot = (Autopilot.PX4 if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4
                              else Autopilot.ARDUPILOT)
            self._hb_mono = mono
            self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode, name = (px4_mode(msg.custom_mode) if self.autopilot is Autopilot.PX4
                          else copter_mode(msg.custom_mode))
            self._mode, self._mode_name = mode, name
            req = self._mode_request
            if req is not None and mode is req[0]:
                self._mode_request = None
            if self._in_control and mode is not Mode.OFFBOARD and self._mode_request is None:
                # Someone else (RC pilot, GCS, the autopilot's failsafe) took control: stop
                # streaming at once, never fight for it.
                self._in_control = False
                self._streaming = False
                self.external_mode_change = (self.clock.now(mono), name)
            return
        if src != self.target_system:
            return
        self._last_rx_mono = mono
        self._seen.add(typ)
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and typ != "SET_POSITION_TARGET_LOCAL_NED":
            self.clock.update(tb / 1000.0, mono)
        vt = self.clock.t_s if self.clock.t_s is not None else 0.0
        if typ == "LOCAL_POSITION_NED":
            self._pos = (msg.x, msg.y, msg.z)
            self._vel = (msg.vx, msg.vy, msg.vz)
            self._pos_t = msg.time_boot_ms / 1000.0
        elif typ == "NAMED_VALUE_FLOAT":
            name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
            if name.rstrip("\x00") == "ODOR":
                self._odour, self._odour_t = float(msg.value), msg.time_boot_ms / 1000.0
                self._odour_hist.append((self._odour_t, self._odour))
        elif typ == "WIND_COV":
            # PX4: wind_x/wind_y are the north/east air velocity (where it blows TO).
            self._wind = (float(msg.wind_x), float(msg.wind_y))
            # time_usec may be boot or UNIX time (MAVLink allows both): trust it only as a
            # boot time (not ahead of the vehicle clock), else stamp on receipt, so that an
            # estimate that stops arriving always ages.
            t = msg.time_usec / 1e6
            self._wind_t = t if 0 < t <= vt + 1.0 else vt
        elif typ == "WIND":
            self._wind = wind_from_ardupilot(msg.direction, msg.speed)
            self._wind_t = vt
        elif typ == "SYS_STATUS":
            self._battery = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
            pre = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            if msg.onboard_control_sensors_present & pre:  # PX4 and ArduPilot report it
                self._ready = bool(msg.onboard_control_sensors_health & pre)
        elif typ == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                self._battery = float(msg.battery_remaining)
        elif typ == "EXTENDED_SYS_STATE":
            self._landed = LANDED.get(msg.landed_state, LandedState.UNDEFINED)
        elif typ == "GLOBAL_POSITION_INT":
            self._amsl_m, self._rel_alt_m = msg.alt / 1000.0, msg.relative_alt / 1000.0
        elif typ == "HOME_POSITION":
            self._home_amsl_m = msg.altitude / 1000.0
        elif typ == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our clock, echoing theirs (standard)
                self._send(self.conn.mav.timesync_send, time.monotonic_ns(), msg.ts1)
        elif typ == "COMMAND_ACK":
            # On a shared link the autopilot also answers a ground station: only acks
            # addressed to us (0 = unaddressed, MAVLink 1 or an old autopilot) count.
            if getattr(msg, "target_system", 0) in (0, self.source_system):
                self._acks[msg.command] = (msg.result, mono)
        elif typ == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            self.statustext.append((vt, text.rstrip("\x00")))

    # ------------------------------------------------------------------ telemetry
    def telemetry(self) -> Telemetry:
        with self._lock:
            mono = time.monotonic()
            now = self.clock.now(mono)
            t = self.clock.t_s if self.clock.t_s is not None else 0.0
            hb_age = None if self._hb_mono is None else (mono - self._hb_mono) * self.clock.ratio
            return Telemetry(
                t_s=t, position_ned_m=self._pos, velocity_ned_m_s=self._vel, armed=self._armed,
                mode=self._mode, mode_name=self._mode_name, landed=self._landed,
                battery_pct=self._battery, wind_ned_m_s=self._wind,
                wind_age_s=None if self._wind_t is None else max(0.0, now - self._wind_t),
                odour=self._odour,
                odour_age_s=None if self._odour_t is None else max(0.0, now - self._odour_t),
                heartbeat_age_s=hb_age, link_ok=hb_age is not None and hb_age < 3.0,
                position_t_s=self._pos_t, ready_to_arm=self._ready,
            )

    def odour_peak_since(self, t_s: float) -> float | None:
        with self._lock:
            vals = [c for t, c in self._odour_hist if t > t_s + 1e-9]
        return max(vals) if vals else None

    def wait_until(self, t_s: float, timeout_s: float) -> Telemetry:
        w0 = time.monotonic()
        with self._cond:
            reboots = self.clock.reboots
            while not self._closed.is_set():
                if self.clock.t_s is not None and self.clock.t_s >= t_s - 1e-6:
                    break
                if self.clock.reboots != reboots:
                    break  # vehicle time went back: t_s is on the old clock
                # Silence counts from the call at the earliest (as FakeVehicle does): on a
                # link that is already silent, every call still waits its timeout instead
                # of returning at once (the link-lost loop would spin a core).
                last = max(self._last_rx_mono or self._hb_mono or w0, w0)
                silent_s = (time.monotonic() - last) * self.clock.ratio
                if silent_s >= timeout_s:
                    break
                self._cond.wait(0.02)
        return self.telemetry()

    # ------------------------------------------------------------------ stream
    def _send_setpoint_if_due(self, mono: float, from_rx: bool) -> None:
        """Send the current setpoint if one is due. Two triggers, both in vehicle time:
        (1) the wall time since the last send scaled by the measured vehicle/wall ratio
        (monotonic, so a backlog of old telemetry cannot pause the stream); (2) from the
        receiver, the newest vehicle time seen has advanced a period past the last stamp
        sent (exact even when the ratio estimate lags a change of simulation speed)."""
        period = 1.0 / self.setpoint_rate_hz
        with self._lock:
            if not self._streaming:
                return
            t_seen = self.clock.t_s or 0.0
            by_wall = (mono - self._last_sp_mono) * self.clock.ratio >= period
            since_wall = (mono - self._last_sp_mono) * self.clock.ratio
            # (the half-period floor stops the two triggers doubling the rate)
            by_vt = from_rx and t_seen - self._last_sp_stamp >= period and since_wall >= 0.5 * period
            if not (by_wall or by_vt):
                return
            self._last_sp_mono, self._last_sp_stamp = mono, t_seen
            sp = self._setpoint
            if self.sessions:
                self.sessions[-1].append(self.clock.now(mono))
        self._send(self.conn.mav.set_position_target_local_ned_send, int(t_seen * 1000) & 0xFFFFFFFF,
                   self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
                   VELOCITY_ONLY_MASK, 0, 0, 0, sp[0], sp[1], sp[2], 0, 0, 0, 0, 0)

    def _stream_loop(self) -> None:
        while not self._closed.is_set():
            try:
                self._stream_once()
            except Exception as e:  # keep streaming whatever happens
                self.stream_errors += 1
                self.last_stream_error = repr(e)
                time.sleep(0.001)

    def _stream_once(self) -> None:
        last_hb = -math.inf
        period = 1.0 / self.setpoint_rate_hz
        while not self._closed.is_set():
            mono = time.monotonic()
            ratio = self.clock.ratio
            if (mono - last_hb) * ratio >= 1.0:
                self._send_heartbeat()
                last_hb = mono
            self._send_setpoint_if_due(mono, from_rx=False)
            due = min(self._last_sp_mono + period / ratio if self._streaming else math.inf,
                      last_hb + 1.0 / ratio)
            self._closed.wait(min(0.02, max(0.0005, due - time.monotonic())))

    def set_velocity(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        with self._lock:
            self._setpoint = (float(north_m_s), float(east_m_s), float(down_m_s))

    def _start_stream(self) -> None:
        with self._lock:
            if not self._streaming:
                self._streaming = True
                self.sessions.append([])

    def stop_commanding(self) -> None:
        with self._lock:
            self._streaming = False
            self._in_control = False
            self._mode_request = None

    # ------------------------------------------------------------------ commands
    def _command(self, name: str, command: int, *params: float, retries: int = 2) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            with self._lock:
                self._acks.pop(command, None)
                vt0, w0 = self.clock.now(), time.monotonic()
            self._send(self.conn.mav.command_long_send, self.target_system, self.target_component,
                       command, attempt, *p)
            with self._cond:
                while True:
                    ack = self._acks.get(command)
                    if ack is not None and ack[0] != mavlink.MAV_RESULT_IN_PROGRESS:
                        break
                    if (self.clock.now() - vt0 > _ACK_TIMEOUT_S
                            or time.monotonic() - w0 > _ACK_WALL_BACKSTOP_S or self._closed.is_set()):
                        ack = None
                        break
                    self._cond.wait(0.01)
                vt1 = self.clock.now()
            if ack is None:
                continue
            self.command_latency.append({"command": name, "wall_s": ack[1] - w0, "vehicle_s": vt1 - vt0})
            if ack[0] == mavlink.MAV_RESULT_ACCEPTED:
                return
            raise CommandRejected(name, _RESULTS.get(ack[0], str(ack[0])))
        if self.telemetry().link_ok:
            raise CommandRejected(name, "TIMEOUT")
        raise LinkLost(f"{name}: no acknowledgement, link lost")

    def _request_missing_streams(self) -> None:
        wind = "WIND_COV" if self.autopilot is Autopilot.PX4 else "WIND"
        for name, rate_hz in (("LOCAL_POSITION_NED", 20.0), ("EXTENDED_SYS_STATE", 2.0),
                              ("SYS_STATUS", 2.0), ("GLOBAL_POSITION_INT", 5.0), (wind, 5.0)):
            if name not in self._seen:
                self._request_interval(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), rate_hz)

    def _request_interval(self, msg_id: int, rate_hz: float) -> None:
        self._send(self.conn.mav.command_long_send, self.target_system, self.target_component,
                   mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)

    def _set_mode(self, mode: Mode, confirm_s: float = 2.0) -> None:
        with self._lock:
            self._mode_request = (mode, self.clock.now())
        try:
            if self.autopilot is Autopilot.PX4:
                main, sub = PX4_MODES[mode]
                self._command(f"set mode {mode.value}", mavlink.MAV_CMD_DO_SET_MODE,
                              mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
            else:
                self._command(f"set mode {mode.value}", mavlink.MAV_CMD_DO_SET_MODE,
                              mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES[mode])
        except Exception:
            with self._lock:
                self._mode_request = None
            raise
        self._confirm_mode(mode, confirm_s)

    def _confirm_mode(self, mode: Mode, confirm_s: float = 2.0) -> None:
        # Wait for the heartbeat to show it (vehicle time), so a later different mode is
        # somebody else's doing.
        with self._cond:
            t0, w0 = self.clock.now(), time.monotonic()
            while self._mode is not mode and self.clock.now() - t0 < confirm_s \
                    and time.monotonic() - w0 < _ACK_WALL_BACKSTOP_S:
                self._cond.wait(0.01)
            self._mode_request = None
            if self._mode is not mode:
                raise CommandRejected(f"set mode {mode.value}", f"accepted but mode is {self._mode_name}")

    def arm(self) -> None:
        if self.autopilot is Autopilot.ARDUPILOT and self._mode is not Mode.OFFBOARD:
            self._set_mode(Mode.OFFBOARD)  # ArduPilot takes off from GUIDED
        self._command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=0)
        # The heartbeat (1 Hz) is the source of truth for the armed flag: wait for it.
        with self._cond:
            t0, w0 = self.clock.now(), time.monotonic()
            while not self._armed and self.clock.now() - t0 < 2.5 \
                    and time.monotonic() - w0 < _ACK_WALL_BACKSTOP_S:
                self._cond.wait(0.01)
            if not self._armed:
                raise CommandRejected("arm", "accepted but the vehicle does not report armed")

    def takeoff(self, altitude_m: float) -> None:
        nan = float("nan")
        if self.autopilot is Autopilot.PX4:
            with self._lock:
                home = self._home_amsl_m
                if home is None and self._amsl_m is not None and self._rel_alt_m is not None:
                    home = self._amsl_m - self._rel_alt_m
            if home is None:
                raise CommandRejected("takeoff", "home altitude unknown (no HOME_POSITION)")
            self._command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, nan, nan, nan,
                          home + altitude_m)
        else:
            self._command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    def start_offboard(self) -> None:
        self._start_stream()
        if self.autopilot is Autopilot.PX4 and self._mode is not Mode.OFFBOARD:
            # PX4 refuses OFFBOARD until setpoints arrive at > 2 Hz: stream ~0.5 s first.
            with self._cond:
                t0, w0 = self.clock.now(), time.monotonic()
                while self.clock.now() - t0 < 0.5 and time.monotonic() - w0 < 2.0:
                    self._cond.wait(0.01)
        try:
            if self._mode is not Mode.OFFBOARD:
                self._set_mode(Mode.OFFBOARD)
        except Exception:
            self.stop_commanding()
            raise
        with self._lock:
            self._in_control = True
            self.external_mode_change = None

    def _hand_over(self, mode: Mode) -> None:
        with self._lock:
            self._in_control = False
        try:
            self._set_mode(mode)
        finally:
            self.stop_commanding()

    def hold(self) -> None:
        self._hand_over(Mode.HOLD)

    def _nav_command(self, name: str, mode: Mode, command: int, *params: float) -> None:
        with self._lock:
            self._in_control = False
            self._mode_request = (mode, self.clock.now())
        try:
            self._command(name, command, *params)
            self._confirm_mode(mode)
        finally:
            self.stop_commanding()

    def land(self) -> None:
        nan = float("nan")
        self._nav_command("land", Mode.LAND, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    def return_to_launch(self) -> None:
        self._nav_command("rtl", Mode.RTL, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    # ------------------------------------------------------------------ stats
    def stream_stats(self) -> dict:
        """Setpoint rate in vehicle time over the stream sessions (mean, worst 1-s window,
        longest gap), and the command round-trip latencies (wall and vehicle time)."""
        n, span, gaps, windows = 0, 0.0, [], []
        for sent in self.sessions:
            n += len(sent)
            if len(sent) < 2:
                continue
            span += sent[-1] - sent[0]
            gaps += [b - a for a, b in zip(sent, sent[1:], strict=False)]
            j = 0
            for i, t in enumerate(sent):
                while sent[j] < t - 1.0:
                    j += 1
                if t - sent[0] >= 1.0:
                    windows.append(i - j + 1)  # setpoints in the vehicle second ending here
        windows.sort()
        return {
            "setpoints_sent": n,
            "stream_vehicle_s": span,
            "mean_rate_hz": (n - len(self.sessions)) / span if span > 0 else float("nan"),
            "min_rate_1s_hz": windows[0] if windows else float("nan"),
            "p01_rate_1s_hz": windows[len(windows) // 100] if windows else float("nan"),
            "windows_1s": len(windows),
            "windows_below_10hz": sum(1 for w in windows if w < 10),
            "max_gap_s": max(gaps) if gaps else float("nan"),
            "commands": list(self.command_latency),
        }
