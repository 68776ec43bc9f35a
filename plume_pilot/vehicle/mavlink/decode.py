"""Pure decoding: a received MAVLink message updates the pilot's :class:`VehicleState`; a
state and a time make a :class:`Telemetry` snapshot. No sockets, threads or clocks here
(times are passed in), so every rule can be unit-tested with hand-built messages.

Autopilot differences decoded here:
* modes: PX4 custom_mode = main << 16 | sub << 24; ArduPilot Copter mode numbers;
* wind: PX4 WIND_COV (wind_x north, wind_y east, where the air goes TO); ArduPilot WIND
  (direction it comes FROM, deg): converted to an air-velocity vector N, E.
"""

from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
# The dialect module itself, not mavutil.mavlink: that global is whatever dialect was
# selected last (MAVLink 1 'all' if mavutil was imported before MAVLINK20 was set), and
# its classes (MAVError, MAVLink_unknown) would not match the connection's frames.
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from plume_pilot.vehicle.base import Autopilot, LandedState, Mode, Telemetry  # noqa: E402
from plume_pilot.vehicle.mavlink.clock import VehicleClock  # noqa: E402

# PX4 main / sub modes (px4_custom_mode.h).
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW"}
PX4_MODES = {  # neutral mode -> (main, sub)
    Mode.OFFBOARD: (6, 0),
    Mode.HOLD: (4, 3),
    Mode.TAKEOFF: (4, 2),
    Mode.LAND: (4, 6),
    Mode.RTL: (4, 5),
    Mode.MISSION: (4, 4),
    Mode.MANUAL: (3, 0),
}
COPTER = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
}
COPTER_NEUTRAL = {
    "GUIDED": Mode.OFFBOARD,
    "LOITER": Mode.HOLD,
    "BRAKE": Mode.HOLD,
    "LAND": Mode.LAND,
    "RTL": Mode.RTL,
    "AUTO": Mode.MISSION,
}
COPTER_MODES = {Mode.OFFBOARD: 4, Mode.HOLD: 5, Mode.LAND: 9, Mode.RTL: 6, Mode.MISSION: 3}

LANDED = {
    0: LandedState.UNDEFINED,
    1: LandedState.ON_GROUND,
    2: LandedState.IN_AIR,
    3: LandedState.TAKEOFF,
    4: LandedState.LANDING,
}

# A heartbeat older than this (vehicle time) means the link is lost.
LINK_LOST_AFTER_S = 3.0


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
    return COPTER_NEUTRAL.get(
        name, Mode.MANUAL if name in ("STABILIZE", "ACRO", "ALT_HOLD", "POSHOLD") else Mode.UNKNOWN
    ), name


def wind_from_ardupilot(direction_deg: float, speed_m_s: float) -> tuple[float, float]:
    """ArduPilot WIND: ``direction`` is where the wind comes FROM (compass deg). Returns the
    air velocity (where it goes TO), north and east, m/s."""
    r = math.radians(direction_deg)
    return (-speed_m_s * math.cos(r), -speed_m_s * math.sin(r))


@dataclass
class VehicleState:
    """Everything the pilot has learned from the autopilot. Host-monotonic times end in
    ``_mono``; vehicle times in ``_t``."""

    autopilot: Autopilot = Autopilot.PX4
    target_system: int = 1
    target_component: int = 1
    hb_mono: float | None = None
    hb_t: float | None = None  # vehicle time when the last heartbeat was taken (lockstep ages)
    last_rx_mono: float | None = None
    mode: Mode = Mode.UNKNOWN
    mode_name: str = "UNKNOWN"
    armed: bool = False
    landed: LandedState = LandedState.UNDEFINED
    pos: tuple[float, float, float] | None = None
    vel: tuple[float, float, float] | None = None
    pos_t: float | None = None
    battery: float | None = None
    wind: tuple[float, float] | None = None
    wind_t: float | None = None
    odour: float | None = None
    odour_t: float | None = None
    odour_hist: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=400))
    home_amsl_m: float | None = None
    amsl_m: float | None = None
    rel_alt_m: float | None = None
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)  # command -> (result, mono)
    seen: set[str] = field(default_factory=set)  # message types received from the autopilot
    ready: bool = True  # SYS_STATUS pre-arm check (True if not reported)
    statustext: deque[tuple[float, str]] = field(default_factory=lambda: deque(maxlen=200))
    # Frames taken from the autopilot locked on, and the frames its sequence numbers say
    # never arrived (or were never applied): the pilot's measure of lost telemetry.
    rx_frames: int = 0
    rx_lost: int = 0
    last_seq: int | None = None


def missing_streams(st: VehicleState, extra: tuple[tuple[str, float], ...] = ()) -> list[tuple[int, float]]:
    """(message id, rate Hz) of the streams the pilot needs and has not yet received, with
    ``extra`` ones a backend needs too: what to ask for with SET_MESSAGE_INTERVAL."""
    wind = "WIND_COV" if st.autopilot is Autopilot.PX4 else "WIND"
    wanted = (
        ("LOCAL_POSITION_NED", 20.0),
        ("EXTENDED_SYS_STATE", 2.0),
        ("SYS_STATUS", 2.0),
        ("GLOBAL_POSITION_INT", 5.0),
        (wind, 5.0),
        *extra,
    )
    return [(getattr(mavlink, f"MAVLINK_MSG_ID_{n}"), hz) for n, hz in wanted if n not in st.seen]


def _count_frame(st: VehicleState, msg) -> None:
    seq = msg.get_seq()
    if st.last_seq is not None:
        st.rx_lost += (seq - st.last_seq - 1) % 256
    st.last_seq = seq
    st.rx_frames += 1


def apply(st: VehicleState, msg, mono: float, vclock: VehicleClock, own_system: int) -> bool:
    """Update ``st`` (and ``vclock``) from ``msg`` received at host time ``mono``.

    Only the autopilot locked on (sysid and compid of the first autopilot HEARTBEAT) is
    listened to. Returns True if the message was taken into account (the caller reacts to
    HEARTBEAT mode changes and TIMESYNC requests), False if ignored.
    ``own_system`` is the pilot's system id (only acks addressed to it count).
    """
    typ = msg.get_type()
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if typ == "HEARTBEAT":
        return _heartbeat(st, msg, src, mono, vclock)
    if st.hb_mono is None or src != (st.target_system, st.target_component):
        return False  # not (yet) the autopilot we locked on
    _count_frame(st, msg)
    tb = getattr(msg, "time_boot_ms", None)
    if tb is not None and typ != "SET_POSITION_TARGET_LOCAL_NED" and not vclock.update(tb / 1000.0, mono):
        return False  # a stamp far off the vehicle clock: neither its time nor its data
    st.last_rx_mono = mono
    st.seen.add(typ)
    vt = vclock.t_s if vclock.t_s is not None else 0.0
    _take(st, typ, msg, mono, vt, own_system)
    return True


def _heartbeat(st: VehicleState, msg, src: tuple[int, int], mono: float, vclock: VehicleClock) -> bool:
    """An autopilot HEARTBEAT: lock on the first one heard, then its armed state and mode
    (False: not an autopilot, or not the one locked on)."""
    if msg.autopilot not in (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
        return False  # a GCS or another companion
    if st.hb_mono is None:
        # Lock on the first autopilot: from now on only its frames count.
        st.target_system, st.target_component = src
    elif src != (st.target_system, st.target_component):
        return False
    _count_frame(st, msg)
    st.autopilot = Autopilot.PX4 if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4 else Autopilot.ARDUPILOT
    st.hb_mono = mono
    st.hb_t = vclock.t_s if vclock.t_s is not None else 0.0
    st.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    st.mode, st.mode_name = (
        px4_mode(msg.custom_mode) if st.autopilot is Autopilot.PX4 else copter_mode(msg.custom_mode)
    )
    return True


def _take(st: VehicleState, typ: str, msg, mono: float, vt: float, own_system: int) -> None:
    """The data of a message from the autopilot locked on, received at host time ``mono`` and
    vehicle time ``vt``."""
    if typ == "LOCAL_POSITION_NED":
        st.pos = (msg.x, msg.y, msg.z)
        st.vel = (msg.vx, msg.vy, msg.vz)
        st.pos_t = msg.time_boot_ms / 1000.0
    elif typ == "NAMED_VALUE_FLOAT":
        name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
        if name.rstrip("\x00") == "ODOR":
            st.odour, st.odour_t = float(msg.value), msg.time_boot_ms / 1000.0
            st.odour_hist.append((st.odour_t, st.odour))
    elif typ == "WIND_COV":
        # PX4: wind_x/wind_y are the north/east air velocity (where it blows TO).
        st.wind = (float(msg.wind_x), float(msg.wind_y))
        # time_usec may be boot or UNIX time (MAVLink allows both): trust it only as a
        # boot time (not ahead of the vehicle clock), else stamp on receipt, so that an
        # estimate that stops arriving always ages.
        t = msg.time_usec / 1e6
        st.wind_t = t if 0 < t <= vt + 1.0 else vt
    elif typ == "WIND":
        st.wind = wind_from_ardupilot(msg.direction, msg.speed)
        st.wind_t = vt
    elif typ == "SYS_STATUS":
        st.battery = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
        pre = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        # ArduPilot marks the pre-arm check present and clears its health bit while a check
        # fails (GCS_Common.cpp); PX4 never sets it present, only the health bit when it
        # can arm in the current mode (mavlink/streams/SYS_STATUS.hpp, can_arm_mode_flags).
        if msg.onboard_control_sensors_present & pre or st.autopilot is Autopilot.PX4:
            st.ready = bool(msg.onboard_control_sensors_health & pre)
    elif typ == "BATTERY_STATUS":
        if msg.battery_remaining >= 0:
            st.battery = float(msg.battery_remaining)
    elif typ == "EXTENDED_SYS_STATE":
        st.landed = LANDED.get(msg.landed_state, LandedState.UNDEFINED)
    elif typ == "GLOBAL_POSITION_INT":
        st.amsl_m, st.rel_alt_m = msg.alt / 1000.0, msg.relative_alt / 1000.0
    elif typ == "HOME_POSITION":
        st.home_amsl_m = msg.altitude / 1000.0
    elif typ == "COMMAND_ACK":
        # On a shared link the autopilot also answers a ground station: only acks
        # addressed to us (0 = unaddressed, MAVLink 1 or an old autopilot) count.
        if getattr(msg, "target_system", 0) in (0, own_system):
            st.acks[msg.command] = (msg.result, mono)
    elif typ == "STATUSTEXT":
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
        st.statustext.append((vt, text.rstrip("\x00")))


def heartbeat_age_s(st: VehicleState, vclock: VehicleClock, mono: float) -> float | None:
    """Vehicle seconds since the last autopilot heartbeat (None: never). In lockstep, from
    the vehicle times consumed (plus a silent link's stall), not the host clock."""
    if vclock.lockstep:
        return None if st.hb_t is None else max(0.0, vclock.now() - st.hb_t)
    return None if st.hb_mono is None else (mono - st.hb_mono) * vclock.ratio


def snapshot(st: VehicleState, vclock: VehicleClock, mono: float) -> Telemetry:
    """The telemetry snapshot at host time ``mono``."""
    now = vclock.now(mono)
    t = vclock.t_s if vclock.t_s is not None else 0.0
    hb_age = heartbeat_age_s(st, vclock, mono)
    return Telemetry(
        t_s=t,
        position_ned_m=st.pos,
        velocity_ned_m_s=st.vel,
        armed=st.armed,
        mode=st.mode,
        mode_name=st.mode_name,
        landed=st.landed,
        battery_pct=st.battery,
        wind_ned_m_s=st.wind,
        wind_age_s=None if st.wind_t is None else max(0.0, now - st.wind_t),
        odour=st.odour,
        odour_age_s=None if st.odour_t is None else max(0.0, now - st.odour_t),
        heartbeat_age_s=hb_age,
        link_ok=hb_age is not None and hb_age < LINK_LOST_AFTER_S,
        position_t_s=st.pos_t,
        ready_to_arm=st.ready,
    )


def stamp_ms(st: VehicleState, msg) -> int | None:
    """Lockstep: the vehicle time (ms) a message from the autopilot is stamped with, if any:
    ``time_boot_ms``, or a TIMESYNC request's ``ts1`` (the SITL's time in ns). None for
    unstamped messages (HEARTBEAT, COMMAND_ACK...) and other systems' messages."""
    if st.hb_mono is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != (
        st.target_system,
        st.target_component,
    ):
        return None
    typ = msg.get_type()
    if typ == "TIMESYNC":
        return int(msg.ts1 // 1_000_000) if msg.tc1 == 0 and msg.ts1 > 0 else None
    if typ == "SET_POSITION_TARGET_LOCAL_NED":
        return None
    tb = getattr(msg, "time_boot_ms", None)
    return None if tb is None else int(tb)


def odour_peak_since(st: VehicleState, t_s: float) -> float | None:
    """The strongest odour reading stamped after vehicle time ``t_s`` (None if none)."""
    vals = [c for t, c in st.odour_hist if t > t_s + 1e-9]
    return max(vals) if vals else None
