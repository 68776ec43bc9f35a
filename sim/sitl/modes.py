"""Flight-mode encodings of the two autopilot flavours.

Internal mode names are the flavour's own (PX4: ``AUTO.LOITER``...; ArduPilot Copter:
``GUIDED``...). Each maps to a wire encoding (PX4: custom_mode = main << 16 | sub << 24;
ArduPilot: custom_mode = the Copter mode number) and to a behaviour the kinematics know:
``hold``, ``takeoff``, ``land``, ``rtl``, ``offboard`` (PX4), ``guided`` (ArduPilot).
"""

from __future__ import annotations

PX4 = "px4"
ARDUPILOT = "ardupilot"
FLAVOURS = (PX4, ARDUPILOT)

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}

# name -> (main, sub, behaviour)
PX4_MODES: dict[str, tuple[int, int, str]] = {
    "MANUAL": (1, 0, "hold"),
    "ALTCTL": (2, 0, "hold"),
    "POSCTL": (3, 0, "hold"),
    "STABILIZED": (7, 0, "hold"),
    "AUTO.TAKEOFF": (4, 2, "takeoff"),
    "AUTO.LOITER": (4, 3, "hold"),
    "AUTO.MISSION": (4, 4, "hold"),
    "AUTO.RTL": (4, 5, "rtl"),
    "AUTO.LAND": (4, 6, "land"),
    "OFFBOARD": (6, 0, "offboard"),
}

# ArduPilot Copter: name -> (number, behaviour)
APM_MODES: dict[str, tuple[int, str]] = {
    "STABILIZE": (0, "hold"),
    "ALT_HOLD": (2, "hold"),
    "AUTO": (3, "hold"),
    "GUIDED": (4, "guided"),
    "LOITER": (5, "hold"),
    "RTL": (6, "rtl"),
    "LAND": (9, "land"),
    "POSHOLD": (16, "hold"),
    "BRAKE": (17, "hold"),
}
APM_BY_NUMBER = {num: name for name, (num, _) in APM_MODES.items()}

# Generic names (scenario faults) -> flavour mode.
GENERIC = {
    PX4: {"POSCTL": "POSCTL", "LOITER": "AUTO.LOITER", "ALTCTL": "ALTCTL", "BRAKE": "AUTO.LOITER",
          "LAND": "AUTO.LAND", "RTL": "AUTO.RTL"},
    ARDUPILOT: {"POSCTL": "POSHOLD", "LOITER": "LOITER", "ALTCTL": "ALT_HOLD", "BRAKE": "BRAKE",
                "LAND": "LAND", "RTL": "RTL"},
}


def behaviour(flavour: str, mode: str) -> str:
    return PX4_MODES[mode][2] if flavour == PX4 else APM_MODES[mode][1]


def custom_mode(flavour: str, mode: str) -> int:
    """Wire encoding of a mode (HEARTBEAT.custom_mode)."""
    if flavour == PX4:
        main, sub, _ = PX4_MODES[mode]
        return (main << 16) | (sub << 24)
    return APM_MODES[mode][0]


def px4_mode_from(main: int, sub: int) -> str | None:
    for name, (m, s, _) in PX4_MODES.items():
        if m == main and (s == sub or (m != 4 and s == 0)):
            return name
    if main != 4:
        for name, (m, _s, _) in PX4_MODES.items():
            if m == main:
                return name
    return None


def px4_mode_from_custom(custom: int) -> str | None:
    return px4_mode_from((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)


def hold_mode(flavour: str) -> str:
    return "AUTO.LOITER" if flavour == PX4 else "LOITER"


def land_mode(flavour: str) -> str:
    return "AUTO.LAND" if flavour == PX4 else "LAND"


def rtl_mode(flavour: str) -> str:
    return "AUTO.RTL" if flavour == PX4 else "RTL"
