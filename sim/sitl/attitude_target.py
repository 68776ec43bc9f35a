"""SET_ATTITUDE_TARGET: an attitude (quaternion) and a thrust from an offboard client, as the
vehicle models fly it (``AttitudeTarget``), decoded per flavour.

PX4 (``MavlinkReceiver::handle_message_set_attitude_target``): the quaternion and the
collective thrust (body -z, 0..1 of full thrust) become the attitude setpoint, flown in
OFFBOARD; every such message refreshes the offboard signal. ArduPilot
(``GCS_MAVLINK_Copter::handle_message_set_attitude_target``, GUIDED only): the thrust is a
climb rate (0.5 = hold) unless GUID_OPTIONS bit 3 says thrust. Body rates
(``BodyRateTarget``): PX4's rate setpoint (ATTITUDE_IGNORE with roll and pitch rates), and
ArduCopter's rate control (ATTITUDE_IGNORE) and its attitude advanced by the rates
(``AC_AttitudeControl::input_quaternion``), are flown as an attitude that turns at the body
rates, which the vehicle models follow with their attitude lag. Sources and deviations:
sim/sitl/CONTRACT.md "Attitude targets".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# ATTITUDE_TARGET_TYPEMASK bits.
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE = 1, 2, 4
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128
RATES_IGNORE = ROLL_RATE_IGNORE | PITCH_RATE_IGNORE | YAW_RATE_IGNORE
# ArduCopter GUID_OPTIONS bit 3: SetAttitudeTarget_ThrustAsThrust.
GUID_OPT_THRUST_AS_THRUST = 8
LEVEL = (0.0, 0.0, -1.0)


@dataclass(frozen=True)
class AttitudeTarget:
    """``thrust_dir_ned``: where the thrust pushes (unit, NED; level = (0, 0, -1)).
    ``thrust``: collective thrust, fraction of full; None: ``climb_m_s`` is a climb-rate
    target for the vehicle's vertical controller (ArduPilot's default)."""

    thrust_dir_ned: tuple[float, float, float]
    yaw_rad: float
    thrust: float | None
    climb_m_s: float
    t_us: int
    q: tuple[float, float, float, float] | None = None  # body to NED (w, x, y, z), if known

    @property
    def tilt_rad(self) -> float:
        return math.acos(max(-1.0, min(1.0, -self.thrust_dir_ned[2])))

    def now(self, t_us: int) -> AttitudeTarget:
        """The target at sim time ``t_us`` (an attitude target does not move)."""
        return self


@dataclass(frozen=True)
class BodyRateTarget(AttitudeTarget):
    """An attitude (``q`` at ``t_us``) turning at constant body rates (roll, pitch, yaw,
    rad/s) until the next target: ``now`` is the attitude then."""

    rates_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def now(self, t_us: int) -> AttitudeTarget:
        q = advance(self.q or level_q(self.yaw_rad), self.rates_rad_s, (t_us - self.t_us) * 1e-6)
        d, yaw = thrust_dir_and_yaw(q)
        return AttitudeTarget(d, yaw, self.thrust, self.climb_m_s, self.t_us, q)


def qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def level_q(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def advance(q: tuple[float, ...], rates_rad_s: tuple[float, float, float], dt_s: float):
    """``q`` turned by constant body rates for ``dt_s``: q x exp(w dt / 2) (a constant body
    rate is a rotation about a body-fixed axis)."""
    w = math.sqrt(sum(r * r for r in rates_rad_s))
    if w * dt_s < 1e-12:
        return tuple(q)
    half = 0.5 * w * dt_s
    s = math.sin(half) / w
    return qmul(q, (math.cos(half), rates_rad_s[0] * s, rates_rad_s[1] * s, rates_rad_s[2] * s))


def start_q(
    prev: AttitudeTarget | None, yaw_rad: float, t_us: int, timeout_us: int | None = None
) -> tuple[float, float, float, float]:
    """Where a new body-rate target starts turning from: the target in force now (the
    controllers' own attitude target; level at its heading once older than ``timeout_us``,
    as ArduCopter's angle_control_run levels it), else level at the vehicle's heading."""
    if prev is not None:
        cur = prev.now(t_us)
        if cur.q is not None and (timeout_us is None or t_us - prev.t_us <= timeout_us):
            return (cur.q[0], cur.q[1], cur.q[2], cur.q[3])
        return level_q(cur.yaw_rad)
    return level_q(yaw_rad)


def thrust_dir_and_yaw(q: tuple[float, ...]) -> tuple[tuple[float, float, float], float]:
    """The body -z axis in NED and the yaw of a body-to-NED quaternion (w, x, y, z)."""
    w, x, y, z = q
    d = (-2.0 * (x * z + w * y), -2.0 * (y * z - w * x), -(1.0 - 2.0 * (x * x + y * y)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return d, yaw


def decode(
    msg,
    px4: bool,
    guid_options: int,
    speed_up_m_s: float,
    speed_dn_m_s: float,
    t_us: int,
    q_start: tuple[float, float, float, float] | None = None,
    yaw_rate_now_rad_s: float = 0.0,
):
    """(AttitudeTarget or None, outcome): outcome names what happened, for the counters:
    ``ok``; ``body_rates`` (a BodyRateTarget turning from ``q_start``); ``rates`` (neither an
    attitude nor body rates PX4 takes: ignored); ``nonfinite``; ArduPilot's ``stop`` (an
    input it refuses by stopping: hold here)."""
    m = msg.type_mask
    q = tuple(float(v) for v in msg.q)
    rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
    if not all(math.isfinite(v) for v in (*q, msg.thrust, *rates)):
        return None, "nonfinite"  # a SITL guard (PX4 1.14 has no finiteness check here)
    q0 = q_start or (1.0, 0.0, 0.0, 0.0)
    norm = math.sqrt(sum(v * v for v in q))
    if px4:
        if m & ATTITUDE_IGNORE and m & (ROLL_RATE_IGNORE | PITCH_RATE_IGNORE):
            return None, "rates"
        if m & ATTITUDE_IGNORE:
            # vehicle_rates_setpoint; MulticopterRateControl: a NaN (ignored) yaw rate keeps
            # the measured one. Thrust: fill_thrust, or none with THROTTLE_IGNORE.
            yaw_rate = yaw_rate_now_rad_s if m & YAW_RATE_IGNORE else rates[2]
            thrust = 0.0 if m & THROTTLE_IGNORE else max(0.0, min(float(msg.thrust), 1.0))
            d, yaw = thrust_dir_and_yaw(q0)
            at = BodyRateTarget(d, yaw, thrust, 0.0, t_us, q0, (rates[0], rates[1], yaw_rate))
            return at, "body_rates"
        if norm < 1e-6:
            return None, "nonfinite"
        qn = tuple(v / norm for v in q)
        d, yaw = thrust_dir_and_yaw(qn)
        if m & THRUST_BODY_SET:
            tb = getattr(msg, "thrust_body", (0.0, 0.0, 0.0))
            thrust = -float(tb[2])
        elif m & THROTTLE_IGNORE:
            thrust = 0.0  # PX4 leaves thrust_body zero: no thrust
        else:
            thrust = float(msg.thrust)  # fill_thrust: thrust_body[2] = -thrust (multicopter)
        return AttitudeTarget(
            d, yaw, max(0.0, min(thrust, 1.0)), 0.0, t_us, (qn[0], qn[1], qn[2], qn[3])
        ), "ok"
    if m & THROTTLE_IGNORE:
        return None, "stop"
    if not m & ATTITUDE_IGNORE and abs(norm - 1.0) > 1e-3:  # Quaternion::is_unit_length
        return None, "stop"
    given = m & RATES_IGNORE
    if given not in (0, RATES_IGNORE):
        return None, "stop"  # some body rates given, some not: ill-defined
    body = rates if given == 0 else (0.0, 0.0, 0.0)
    thr_out: float | None = None
    climb = 0.0
    if guid_options & GUID_OPT_THRUST_AS_THRUST:
        thr_out = max(0.0, min(float(msg.thrust), 1.0))
    else:
        thr = max(0.0, min(float(msg.thrust), 1.0))
        if thr > 0.5:
            climb = (thr - 0.5) * 2.0 * speed_up_m_s
        elif thr < 0.5:
            climb = (0.5 - thr) * 2.0 * -speed_dn_m_s
    # ATTITUDE_IGNORE: a zero quaternion, input_rate_bf_roll_pitch_yaw_rads from where the
    # attitude target is; else input_quaternion, the attitude advanced by the rates.
    qa = q0 if m & ATTITUDE_IGNORE else (q[0], q[1], q[2], q[3])
    d, yaw = thrust_dir_and_yaw(qa)
    if m & ATTITUDE_IGNORE or any(body):
        return BodyRateTarget(d, yaw, thr_out, climb, t_us, qa, body), "body_rates"
    return AttitudeTarget(d, yaw, thr_out, climb, t_us, qa), "ok"


def levelled(at: AttitudeTarget) -> AttitudeTarget:
    """ArduPilot's angle_control_run on a timeout: level, same yaw, no climb."""
    return AttitudeTarget(LEVEL, at.yaw_rad, None, 0.0, at.t_us)


def horizontal_accel_m_s2(d: tuple[float, float, float], g: float) -> tuple[float, float]:
    """Horizontal acceleration of a tilt flown at constant altitude: g tan(tilt) towards the
    tilt (the vertical thrust holds the weight)."""
    up = max(-d[2], 0.05)  # beyond ~87 degrees the altitude cannot be held; keep it finite
    return g * d[0] / up, g * d[1] / up
