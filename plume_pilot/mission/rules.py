"""The mission's rules, each small and pure (or holding only its own state), in vehicle
time: plume lost, geofence clamp and breach, altitude hold, wide cast (arrival and the
source estimate are :mod:`plume_pilot.mission.source`'s). The runner
(:mod:`plume_pilot.mission.executor`) wires them to the vehicle."""

from __future__ import annotations

import math

from plume_pilot.mission.schema import Geofence, LostAction, PlumeLost, WideCastConfig


class PlumeLostRule:
    """No detection for ``after_s`` after the last one: the plume is lost. With the
    ``wide_cast`` action a :class:`WideCast` then runs until a detection re-acquires the
    plume or it expires; any other action ends the search."""

    def __init__(self, cfg: PlumeLost) -> None:
        self.cfg = cfg
        self.wide: WideCast | None = None
        self.sweeping = False  # the ``sweep`` action is running (the search flies it)

    def reacquired(self) -> bool:
        """Call on a detection: True if it ended a wide cast or a sweep."""
        was = self.wide is not None or self.sweeping
        self.wide, self.sweeping = None, False
        return was

    def lost_for_s(self, t_s: float, t_last_detection_s: float | None) -> float | None:
        """How long the plume has been lost, once it is declared lost (None before, and
        while a wide cast or a sweep is already running)."""
        if self.wide is not None or self.sweeping or t_last_detection_s is None:
            return None
        lost_for = t_s - t_last_detection_s
        return lost_for if lost_for >= self.cfg.after_s else None

    def start_wide_cast(self, t_s: float) -> bool:
        """Start the wide cast (or mark the sweep running) if that is the action; False if
        the search ends instead."""
        if self.cfg.action is LostAction.SWEEP:
            self.sweeping = True
            return True
        if self.cfg.action is not LostAction.WIDE_CAST:
            return False
        self.wide = WideCast(self.cfg.wide_cast, t_s)
        return True


def geofence_distance_m(pos_ne_m: tuple[float, float], center_ne_m: tuple[float, float]) -> float:
    """Horizontal distance from the fence centre, m."""
    return math.hypot(pos_ne_m[0] - center_ne_m[0], pos_ne_m[1] - center_ne_m[1])


def geofence_breached(
    pos_ned_m: tuple[float, float, float], center_ne_m: tuple[float, float], fence: Geofence
) -> bool:
    """Outside the cylinder (radius or altitude)."""
    r = geofence_distance_m((pos_ned_m[0], pos_ned_m[1]), center_ne_m)
    return r > fence.radius_m or -pos_ned_m[2] > fence.max_altitude_m


def clamp_to_geofence(
    pos_ne_m: tuple[float, float],
    vel_ne_m_s: tuple[float, float],
    center_ne_m: tuple[float, float],
    fence: Geofence,
) -> tuple[float, float]:
    """Limit the outward component of a horizontal velocity so the vehicle slows to a stop
    ``margin_m`` inside the fence; inward and tangential components pass unchanged."""
    rn, re = pos_ne_m[0] - center_ne_m[0], pos_ne_m[1] - center_ne_m[1]
    r = math.hypot(rn, re)
    if r < 1e-9:
        return vel_ne_m_s
    un, ue = rn / r, re / r
    v_out = vel_ne_m_s[0] * un + vel_ne_m_s[1] * ue
    allowed = max(0.0, (fence.radius_m - fence.margin_m - r) / fence.brake_time_s)
    if v_out <= allowed:
        return vel_ne_m_s
    dv = v_out - allowed
    return (vel_ne_m_s[0] - dv * un, vel_ne_m_s[1] - dv * ue)


def altitude_hold_down_m_s(
    down_m: float, target_alt_m: float, gain_per_s: float = 1.0, max_m_s: float = 1.0
) -> float:
    """Vertical velocity (NED down, m/s) that holds ``target_alt_m`` (P controller)."""
    # Target down is -target_alt_m; positive error means the vehicle is too high.
    return max(-max_m_s, min(max_m_s, gain_per_s * (-target_alt_m - down_m)))


def transit_velocity(
    pos_ne_m: tuple[float, float], target_ne_m: tuple[float, float], speed_m_s: float
) -> tuple[tuple[float, float], float]:
    """Velocity towards ``target_ne_m`` (slowing down in the last metre) and the distance."""
    dn, de = target_ne_m[0] - pos_ne_m[0], target_ne_m[1] - pos_ne_m[1]
    dist = math.hypot(dn, de)
    if dist < 1e-12:
        return (0.0, 0.0), dist
    s = min(speed_m_s, dist) / dist
    return (dn * s, de * s), dist


def line_hold_velocity(
    pos_ne_m: tuple[float, float],
    vel_ne_m_s: tuple[float, float],
    anchor_ne_m: tuple[float, float],
    gain_per_s: float,
    max_m_s: float,
) -> tuple[float, float]:
    """``vel_ne_m_s`` plus a correction back onto the line through ``anchor_ne_m`` along it:
    the offset across the line times ``gain_per_s``, at most ``max_m_s``."""
    speed = math.hypot(*vel_ne_m_s)
    if speed < 1e-9:
        return vel_ne_m_s
    dn, de = vel_ne_m_s[0] / speed, vel_ne_m_s[1] / speed
    rn, re = pos_ne_m[0] - anchor_ne_m[0], pos_ne_m[1] - anchor_ne_m[1]
    along = rn * dn + re * de
    cn, ce = -gain_per_s * (rn - along * dn), -gain_per_s * (re - along * de)
    c = math.hypot(cn, ce)
    if c > max_m_s:
        cn, ce = cn * max_m_s / c, ce * max_m_s / c
    return (vel_ne_m_s[0] + cn, vel_ne_m_s[1] + ce)


# Arming refusals that retrying can never cure: the autopilot does not support the command
# (or its parameters, or this message type). Every other refusal is retried until
# failsafes.arm_timeout_s, because the autopilots report refusals that clear by themselves
# (pre-arm checks settling in the first seconds after boot: estimator, GPS, land detector)
# with the same results as lasting ones:
# - PX4 Commander::handle_command (COMPONENT_ARM_DISARM): any arm() refusal, pre-arm checks
#   included, is TEMPORARILY_REJECTED; an unsupported param1 is UNSUPPORTED. Older PX4
#   (<= 1.12) answered DENIED for "Arming denied! Not landed" (the land detector has not yet
#   published after boot) and "Preflight checks have failed".
# - ArduPilot GCS_MAVLINK::handle_command_component_arm_disarm: AP_Arming::arm() failing
#   its pre-arm or arm checks is FAILED; an unsupported param1 is UNSUPPORTED; a command
#   sent as the wrong message type is COMMAND_INT_ONLY.
# - TIMEOUT (no acknowledgement) is the link's, not the autopilot's, word.
_ARMING_PERMANENT = frozenset(
    {"UNSUPPORTED", "COMMAND_INT_ONLY", "COMMAND_LONG_ONLY", "COMMAND_UNSUPPORTED_MAV_FRAME", "CANCELLED"}
)


def arming_retryable(result: str) -> bool:
    """Whether an arming refusal (a MAV_RESULT name, or the backend's own reason) may clear
    by itself, so arming is retried until the arming timeout."""
    return result not in _ARMING_PERMANENT


class WideCast:
    """Crosswind zigzag, legs ``leg_s * growth**k`` alternating sides, first leg half
    length so the sweep is centred where the plume was lost."""

    def __init__(self, cfg: WideCastConfig, t0_s: float) -> None:
        self.cfg, self.t0_s = cfg, t0_s

    def expired(self, t_s: float) -> bool:
        return t_s - self.t0_s >= self.cfg.max_s

    def velocity(self, t_s: float, wind_ne_m_s: tuple[float, float]) -> tuple[float, float]:
        w = math.hypot(*wind_ne_m_s)
        if w < 1e-6:
            return (0.0, 0.0)
        cn, ce = -wind_ne_m_s[1] / w, wind_ne_m_s[0] / w  # crosswind unit vector
        tau = t_s - self.t0_s
        k, end = 0, self.cfg.leg_s / 2
        while tau >= end:
            k += 1
            end += self.cfg.leg_s * self.cfg.growth**k
        side = 1.0 if k % 2 == 0 else -1.0
        return (side * cn * self.cfg.speed_m_s, side * ce * self.cfg.speed_m_s)
