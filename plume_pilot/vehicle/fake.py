"""An in-process fake vehicle with an injected clock: the mission runner's test double, and
a dry-run target for scripted missions.

Time only advances inside :meth:`FakeVehicle.wait_until` (lockstep), so a 5-minute flight
runs in milliseconds and every failsafe can be triggered at an exact vehicle time. The
physics is a first-order velocity response; odour and wind come from injected functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from plume_pilot.vehicle.base import (
    Autopilot,
    CommandRejected,
    LandedState,
    LinkLost,
    Mode,
    Telemetry,
    Vehicle,
)

# (t_s, (n, e, d)) -> concentration or None (sensor silent)
OdourFn = Callable[[float, tuple[float, float, float]], "float | None"]
# (t_s, (n, e, d)) -> (north, east) air velocity or None (no estimate)
WindFn = Callable[[float, tuple[float, float, float]], "tuple[float, float] | None"]


@dataclass
class FakeFaults:
    deny_arming: bool = False
    refuse_offboard: bool = False
    # (t_s, mode): someone else switches the mode at t_s.
    mode_takeover: tuple[float, Mode] | None = None
    # (start_s, duration_s): nothing arrives, commands fail.
    link_drop: tuple[float, float] | None = None
    not_ready_until_s: float = 1.0
    # From this vehicle time no new position arrives (estimator lost it).
    position_lost_after_s: float | None = None


class FakeVehicle(Vehicle):
    """Kinematic quadrotor stand-in. ``dt_s`` is the physics/telemetry step."""

    autopilot = Autopilot.FAKE

    def __init__(
        self,
        odour_fn: OdourFn,
        wind_fn: WindFn,
        *,
        dt_s: float = 0.05,
        start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        velocity_tau_s: float = 0.3,
        max_accel_m_s2: float | None = None,
        max_speed_m_s: float = 5.0,
        climb_speed_m_s: float = 1.0,
        battery_start_pct: float = 100.0,
        battery_drain_pct_s: float = 0.05,
        offboard_loss_s: float = 1.0,
        faults: FakeFaults | None = None,
        guided_takeoff: bool = False,
    ) -> None:
        self.odour_fn, self.wind_fn = odour_fn, wind_fn
        self.dt_s = dt_s
        self.t_s = 0.0
        self.pos = list(start_ned_m)
        self.home = tuple(start_ned_m)
        self.vel = [0.0, 0.0, 0.0]
        self.cmd = (0.0, 0.0, 0.0)
        self.armed = False
        self.mode = Mode.HOLD
        self.streaming = False
        self.tau = velocity_tau_s
        # None: no limit (the default, as the campaign's ideal vehicle flies); a value clips
        # the velocity change per step as the SITL's kinematics do (sim.sitl.kinematics).
        if max_accel_m_s2 is not None and not max_accel_m_s2 > 0:
            raise ValueError(f"max_accel_m_s2: must be > 0, got {max_accel_m_s2}")
        self.max_accel = max_accel_m_s2
        self.max_speed = max_speed_m_s
        self.climb = climb_speed_m_s
        self.battery = battery_start_pct
        self.drain = battery_drain_pct_s
        self.offboard_loss_s = offboard_loss_s
        self.faults = faults or FakeFaults()
        self.takeoff_alt: float | None = None
        # ArduPilot style: arm in GUIDED (OFFBOARD) and climb in it, no take-off mode.
        self.guided_takeoff = guided_takeoff
        self._guided_climb = False
        self.odour: float | None = None
        self.odour_t: float | None = None
        self.odour_hist: list[tuple[float, float]] = []
        self.wind: tuple[float, float] | None = None
        self.wind_t: float | None = None
        self.last_seen_t = 0.0  # newest vehicle time the pilot has received
        self.setpoints: list[tuple[float, tuple[float, float, float]]] = []
        self.commands: list[tuple[float, str]] = []
        self.events: list[tuple[float, str]] = []
        self._stream_stop_t: float | None = None
        self._took_over = False
        self._frozen: tuple[tuple[float, float, float], tuple[float, float, float], float] | None = None
        self.connected = False

    # --- helpers
    def _link_down(self) -> bool:
        d = self.faults.link_drop
        return d is not None and d[0] <= self.t_s < d[0] + d[1]

    def _cmd(self, name: str) -> None:
        if self._link_down():
            raise LinkLost(f"{name}: no acknowledgement (link down)")
        self.commands.append((self.t_s, name))

    def _landed(self) -> LandedState:
        if not self.armed:
            return LandedState.ON_GROUND
        if self.mode is Mode.LAND and self.pos[2] < -0.05:
            return LandedState.LANDING
        return LandedState.IN_AIR if self.pos[2] < -0.1 else LandedState.ON_GROUND

    def _target(self) -> list[float]:
        """The velocity the current mode flies (NED, m/s), and the mode changes that come with
        it (take-off height reached, the offboard stream lost)."""
        if self.mode is Mode.OFFBOARD and self.armed and self._guided_climb:
            assert self.takeoff_alt is not None  # takeoff() set it with _guided_climb
            err = -self.takeoff_alt - self.pos[2]
            target = [0.0, 0.0, max(-self.climb, min(self.climb, 2 * err))]
            self._guided_climb = abs(err) >= 0.05
        elif self.mode is Mode.OFFBOARD and self.armed:
            target = list(self.cmd)
            h = math.hypot(target[0], target[1])
            if h > self.max_speed:
                target[0] *= self.max_speed / h
                target[1] *= self.max_speed / h
            # The stream stopped while in offboard: PX4 falls back to Hold.
            if (
                not self.streaming
                and self._stream_stop_t is not None
                and self.t_s - self._stream_stop_t >= self.offboard_loss_s
            ):
                self.mode = Mode.HOLD
                self.events.append((self.t_s, "offboard_loss_failsafe"))
        elif self.mode is Mode.TAKEOFF and self.armed and self.takeoff_alt is not None:
            err = -self.takeoff_alt - self.pos[2]
            target = [0.0, 0.0, max(-self.climb, min(self.climb, 2 * err))]
            if abs(err) < 0.05:
                self.mode = Mode.HOLD
        elif self.mode is Mode.LAND and self.armed:
            target = [0.0, 0.0, 0.7]
        elif self.mode is Mode.RTL and self.armed:
            dn, de = self.home[0] - self.pos[0], self.home[1] - self.pos[1]
            dist = math.hypot(dn, de)
            if dist > 0.3:
                s = min(2.0, dist) / dist
                target = [dn * s, de * s, 0.0]
            else:
                target = [0.0, 0.0, 0.7]
        else:
            target = [0.0, 0.0, 0.0]
        return target

    def _physics(self) -> None:
        dt = self.dt_s
        if self.armed:
            self.battery = max(0.0, self.battery - self.drain * dt)
        target = self._target()
        a = min(1.0, dt / self.tau)
        dv = [a * (target[i] - self.vel[i]) for i in range(3)]
        if self.max_accel is not None:
            n = math.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2])
            if n > self.max_accel * dt:
                dv = [x * self.max_accel * dt / n for x in dv]
        for i in range(3):
            self.vel[i] += dv[i]
            self.pos[i] += self.vel[i] * dt
        landing = self.mode in (Mode.LAND, Mode.RTL) and self.armed and target[2] > 0
        if self.pos[2] >= 0.0 or (landing and self.pos[2] > -0.1):
            self.pos[2] = 0.0
            self.vel[2] = min(0.0, self.vel[2])
            if landing:
                self.armed = False
                self.events.append((self.t_s, "landed"))
        tk = self.faults.mode_takeover
        if tk is not None and not self._took_over and self.t_s >= tk[0]:
            self._took_over = True
            self.mode = tk[1]
            self.streaming = False
            self.events.append((self.t_s, f"mode_takeover {tk[1].value}"))
        pos = (self.pos[0], self.pos[1], self.pos[2])
        lost = self.faults.position_lost_after_s
        if lost is not None and self.t_s >= lost and self._frozen is None:
            self._frozen = (pos, (self.vel[0], self.vel[1], self.vel[2]), self.t_s)
        c = self.odour_fn(self.t_s, pos)
        if c is not None:
            self.odour, self.odour_t = c, self.t_s
            self.odour_hist.append((self.t_s, c))
            del self.odour_hist[:-400]
        w = self.wind_fn(self.t_s, pos)
        if w is not None:
            self.wind, self.wind_t = w, self.t_s
        if self.streaming:
            self.setpoints.append((self.t_s, self.cmd))

    # --- Vehicle interface
    def connect(self, timeout_s: float = 10.0) -> None:
        self.connected = True

    def telemetry(self) -> Telemetry:
        now = self.last_seen_t
        hb_age = self.t_s - self.last_seen_t
        pos, vel, pos_t = (
            self._frozen
            if self._frozen is not None
            else ((self.pos[0], self.pos[1], self.pos[2]), (self.vel[0], self.vel[1], self.vel[2]), now)
        )
        return Telemetry(
            t_s=now,
            position_ned_m=pos,
            velocity_ned_m_s=vel,
            armed=self.armed,
            mode=self.mode,
            mode_name=self.mode.value,
            landed=self._landed(),
            battery_pct=self.battery,
            wind_ned_m_s=self.wind,
            wind_age_s=None if self.wind_t is None else now - self.wind_t,
            odour=self.odour,
            odour_age_s=None if self.odour_t is None else now - self.odour_t,
            heartbeat_age_s=hb_age,
            link_ok=not self._link_down(),
            ready_to_arm=self.t_s >= self.faults.not_ready_until_s,
            position_t_s=pos_t,
        )

    def odour_peak_since(self, t_s: float) -> float | None:
        vals = [c for t, c in self.odour_hist if t_s + 1e-9 < t <= self.last_seen_t + 1e-9]
        return max(vals) if vals else None

    def wait_until(self, t_s: float, timeout_s: float) -> Telemetry:
        start = self.t_s
        # As over a real link: the pilot's vehicle time is the newest it received, so a wait
        # on a silent link lasts until its timeout.
        while self.last_seen_t < t_s - 1e-9:
            self.t_s = round(self.t_s + self.dt_s, 9)
            self._physics()
            if not self._link_down():
                self.last_seen_t = self.t_s
            elif self.t_s - max(start, self.last_seen_t) >= timeout_s:
                break
        return self.telemetry()

    def arm(self) -> None:
        self._cmd("arm")
        if self.faults.deny_arming:
            raise CommandRejected("arm", "DENIED")
        if self.t_s < self.faults.not_ready_until_s:
            raise CommandRejected("arm", "TEMPORARILY_REJECTED")
        self.armed = True
        if self.guided_takeoff:
            self.mode = Mode.OFFBOARD

    def takeoff(self, altitude_m: float) -> None:
        self._cmd("takeoff")
        if not self.armed:
            raise CommandRejected("takeoff", "DENIED")
        self.takeoff_alt = altitude_m
        if self.guided_takeoff:
            if self.mode is not Mode.OFFBOARD:
                raise CommandRejected("takeoff", "DENIED")
            self._guided_climb = True
        else:
            self.mode = Mode.TAKEOFF

    def start_offboard(self) -> None:
        self._cmd("start_offboard")
        self.streaming = True
        self._stream_stop_t = None
        if self.faults.refuse_offboard:
            self.streaming = False
            self._stream_stop_t = self.t_s
            raise CommandRejected("start_offboard", "DENIED")
        self.mode = Mode.OFFBOARD

    def set_velocity(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        self.cmd = (float(north_m_s), float(east_m_s), float(down_m_s))

    def stop_commanding(self) -> None:
        if self.streaming:
            self.streaming = False
            self._stream_stop_t = self.t_s

    def _set_mode(self, name: str, mode: Mode) -> None:
        self._cmd(name)
        self.mode = mode
        self.stop_commanding()

    def hold(self) -> None:
        self._set_mode("hold", Mode.HOLD)

    def land(self) -> None:
        self._set_mode("land", Mode.LAND)

    def return_to_launch(self) -> None:
        self._set_mode("rtl", Mode.RTL)

    def close(self) -> None:
        self.stop_commanding()
