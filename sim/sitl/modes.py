"""Flight modes of the two autopilot flavours, as an enum.

Each ``FlavourMode`` member is one flavour's own mode (PX4: ``AUTO.LOITER``...; ArduPilot Copter:
``GUIDED``...). It knows its flavour, its name on the wire and in truth records
(``label``), its wire encoding (PX4: custom_mode = main << 16 | sub << 24; ArduPilot:
custom_mode = the Copter mode number) and the ``Behaviour`` the kinematics fly.
"""

from __future__ import annotations

from enum import Enum

PX4 = "px4"
ARDUPILOT = "ardupilot"
FLAVOURS = (PX4, ARDUPILOT)
# AUTOPILOT_VERSION's flight_sw_version (major << 24 | minor << 16 | patch << 8 | type,
# 255 = release), which the PX4 shell's `ver` quotes too: PX4 v1.14.0, ArduCopter 4.5.0.
FLIGHT_SW_VERSION = {
    PX4: (1 << 24) | (14 << 16) | (0 << 8) | 255,
    ARDUPILOT: (4 << 24) | (5 << 16) | (0 << 8) | 255,
}


class Behaviour(Enum):
    """What the vehicle does in a mode (without RC every manual mode holds position)."""

    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"  # PX4
    GUIDED = "guided"  # ArduPilot
    MISSION = "mission"  # the uploaded mission (mission_flight.MissionFlight)
    ORBIT = "orbit"  # PX4 DO_ORBIT: circle a centre
    FOLLOW = "follow"  # PX4 AUTO.FOLLOW_TARGET (follow_target), ArduCopter FOLLOW (ap_follow)


class FlavourMode(Enum):
    """(flavour, label, main / Copter number, PX4 AUTO sub mode, behaviour)."""

    # PX4 main modes and AUTO sub modes (px4_custom_mode.h), in lookup order.
    MANUAL = (PX4, "MANUAL", 1, 0, Behaviour.HOLD)
    ALTCTL = (PX4, "ALTCTL", 2, 0, Behaviour.HOLD)
    POSCTL = (PX4, "POSCTL", 3, 0, Behaviour.HOLD)
    STABILIZED = (PX4, "STABILIZED", 7, 0, Behaviour.HOLD)
    AUTO_TAKEOFF = (PX4, "AUTO.TAKEOFF", 4, 2, Behaviour.TAKEOFF)
    AUTO_LOITER = (PX4, "AUTO.LOITER", 4, 3, Behaviour.HOLD)
    AUTO_MISSION = (PX4, "AUTO.MISSION", 4, 4, Behaviour.MISSION)
    AUTO_RTL = (PX4, "AUTO.RTL", 4, 5, Behaviour.RTL)
    AUTO_LAND = (PX4, "AUTO.LAND", 4, 6, Behaviour.LAND)
    AUTO_FOLLOW_TARGET = (PX4, "AUTO.FOLLOW_TARGET", 4, 8, Behaviour.FOLLOW)
    OFFBOARD = (PX4, "OFFBOARD", 6, 0, Behaviour.OFFBOARD)
    # NAVIGATION_STATE_ORBIT is reported as POSCTL sub mode 1 (PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT);
    # only DO_ORBIT enters it (a mode request for POSCTL/1 is POSCTL).
    ORBIT = (PX4, "ORBIT", 3, 1, Behaviour.ORBIT)
    # ArduPilot Copter mode numbers (ArduCopter/mode.h).
    STABILIZE = (ARDUPILOT, "STABILIZE", 0, 0, Behaviour.HOLD)
    ALT_HOLD = (ARDUPILOT, "ALT_HOLD", 2, 0, Behaviour.HOLD)
    AUTO = (ARDUPILOT, "AUTO", 3, 0, Behaviour.MISSION)
    GUIDED = (ARDUPILOT, "GUIDED", 4, 0, Behaviour.GUIDED)
    LOITER = (ARDUPILOT, "LOITER", 5, 0, Behaviour.HOLD)
    RTL = (ARDUPILOT, "RTL", 6, 0, Behaviour.RTL)
    LAND = (ARDUPILOT, "LAND", 9, 0, Behaviour.LAND)
    POSHOLD = (ARDUPILOT, "POSHOLD", 16, 0, Behaviour.HOLD)
    BRAKE = (ARDUPILOT, "BRAKE", 17, 0, Behaviour.HOLD)
    FOLLOW = (ARDUPILOT, "FOLLOW", 23, 0, Behaviour.FOLLOW)

    def __init__(self, flavour: str, label: str, number: int, sub: int, behaviour: Behaviour) -> None:
        self.flavour = flavour
        self.label = label
        self.number = number
        self.sub = sub
        self.behaviour = behaviour

    @property
    def custom_mode(self) -> int:
        """Wire encoding of the mode (HEARTBEAT.custom_mode)."""
        if self.flavour == PX4:
            return (self.number << 16) | (self.sub << 24)
        return self.number

    @property
    def guided_flag(self) -> bool:
        """HEARTBEAT base_mode GUIDED_ENABLED: every non-hold mode and the position holds."""
        return self.behaviour is not Behaviour.HOLD or self in _POSITION_HOLDS

    @property
    def auto_flag(self) -> bool:
        """HEARTBEAT base_mode AUTO_ENABLED."""
        return self.behaviour in (Behaviour.TAKEOFF, Behaviour.LAND, Behaviour.RTL) or self.label.startswith(
            "AUTO"
        )

    def __str__(self) -> str:
        return self.label


# PX4 modes that need manual control (ModeUtil/mode_requirements.cpp mode_req_manual_control):
# refused by command without RC, as this SITL has none (an RC takeover fault may set them).
PX4_MANUAL_CONTROL_MODES = frozenset(
    {FlavourMode.MANUAL, FlavourMode.ALTCTL, FlavourMode.POSCTL, FlavourMode.STABILIZED}
)
# PX4 modes that run without a position estimate (mode_requirements: no local position).
PX4_NO_POSITION_MODES = frozenset({FlavourMode.MANUAL, FlavourMode.ALTCTL, FlavourMode.STABILIZED})
_POSITION_HOLDS = frozenset(
    {FlavourMode.AUTO_LOITER, FlavourMode.LOITER, FlavourMode.POSCTL, FlavourMode.POSHOLD, FlavourMode.BRAKE}
)
_PX4_MODES = [m for m in FlavourMode if m.flavour == PX4]
# PX4 main modes Commander knows (px4_custom_mode.h): MANUAL ALTCTL POSCTL AUTO ACRO OFFBOARD
# STABILIZED. ACRO is not modelled (it needs manual control: always refused here).
PX4_MAIN_ACRO = 5
PX4_MAIN_MODES = frozenset({1, 2, 3, 4, PX4_MAIN_ACRO, 6, 7})
_APM_BY_NUMBER = {m.number: m for m in FlavourMode if m.flavour == ARDUPILOT}

# Generic names (scenario faults) -> flavour mode.
GENERIC: dict[str, dict[str, FlavourMode]] = {
    PX4: {
        "POSCTL": FlavourMode.POSCTL,
        "LOITER": FlavourMode.AUTO_LOITER,
        "ALTCTL": FlavourMode.ALTCTL,
        "BRAKE": FlavourMode.AUTO_LOITER,
        "LAND": FlavourMode.AUTO_LAND,
        "RTL": FlavourMode.AUTO_RTL,
    },
    ARDUPILOT: {
        "POSCTL": FlavourMode.POSHOLD,
        "LOITER": FlavourMode.LOITER,
        "ALTCTL": FlavourMode.ALT_HOLD,
        "BRAKE": FlavourMode.BRAKE,
        "LAND": FlavourMode.LAND,
        "RTL": FlavourMode.RTL,
    },
}


def px4_mode_from(main: int, sub: int) -> FlavourMode | None:
    """The PX4 mode of (main, sub); a non-AUTO main mode ignores the sub mode."""
    for m in _PX4_MODES:
        if m.number == main and (m.sub == sub or (m.number != 4 and m.sub == 0)):
            return m
    if main != 4:
        for m in _PX4_MODES:
            if m.number == main:
                return m
    return None


def px4_mode_from_custom(custom: int) -> FlavourMode | None:
    return px4_mode_from((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)


def apm_mode_from_number(number: int) -> FlavourMode | None:
    return _APM_BY_NUMBER.get(number)


def boot_mode(flavour: str) -> FlavourMode:
    """PX4 without RC boots in Hold; ArduPilot Copter in STABILIZE."""
    return FlavourMode.AUTO_LOITER if flavour == PX4 else FlavourMode.STABILIZE


def hold_mode(flavour: str) -> FlavourMode:
    return FlavourMode.AUTO_LOITER if flavour == PX4 else FlavourMode.LOITER


def land_mode(flavour: str) -> FlavourMode:
    return FlavourMode.AUTO_LAND if flavour == PX4 else FlavourMode.LAND


def rtl_mode(flavour: str) -> FlavourMode:
    return FlavourMode.AUTO_RTL if flavour == PX4 else FlavourMode.RTL
