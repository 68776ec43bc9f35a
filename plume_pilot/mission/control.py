"""The vehicle loop under every mission stage: stepping in vehicle time, the link, the stop
request, the control, position, battery, geofence and time checks, and commanding through
the geofence clamp and altitude hold. :class:`plume_pilot.mission.executor.MissionRunner`
builds the mission's stages on it."""

from __future__ import annotations

import sys
from collections.abc import Callable

from plume_pilot.mission.outcome import MissionEnd, Outcome
from plume_pilot.mission.rules import (
    altitude_hold_down_m_s,
    clamp_to_geofence,
    geofence_breached,
    geofence_distance_m,
)
from plume_pilot.mission.sample import MissionPhase
from plume_pilot.mission.schema import Action, Mission, RestoreAction
from plume_pilot.vehicle.base import Autopilot, Mode, Telemetry, Vehicle


class VehicleControl:
    """The loop's state and checks for ``mission`` on ``vehicle``; ``on_event(t_s, text)``
    receives status lines."""

    def __init__(
        self, mission: Mission, vehicle: Vehicle, on_event: Callable[[float, str], None] | None = None
    ) -> None:
        self.mission, self.vehicle = mission, vehicle
        self.on_event = on_event or (lambda t, s: print(f"[{t:8.2f}s] {s}", file=sys.stderr))
        self.phase = MissionPhase.PREFLIGHT
        self.dt_s = 1.0 / mission.strategy.step_hz
        self.t_start_s: float | None = None  # vehicle time the mission started
        c = mission.geofence.center_ned_m  # [north, east] (the schema checks it)
        self.fence_center: tuple[float, float] | None = (c[0], c[1]) if c else None
        self.failsafes: list[str] = []
        self.warned: set[str] = set()
        self._stop = False
        self._stop_cause = ""
        self._in_control = False
        self._cmd = (0.0, 0.0, 0.0)
        self.tel: Telemetry | None = None

    # ---- public small parts
    def stop(self, cause: str = "") -> None:
        """Request a clean stop (hold, then end); ``cause`` (``"SIGTERM"``, ``"Ctrl-C"``) is
        named in the outcome's reason. Safe from a signal handler."""
        self._stop_cause = cause
        self._stop = True

    def stop_reason(self, what: str) -> str:
        """``what`` (e.g. "stop requested") with the stop's cause, if one was given."""
        return f"{what} ({self._stop_cause})" if self._stop_cause else what

    def event(self, text: str, t_s: float | None = None) -> None:
        self.on_event(self.tel.t_s if t_s is None and self.tel else (t_s or 0.0), text)

    def warn_once(self, key: str, text: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            self.failsafes.append(key)
            self.event(f"WARNING {text}")

    def step_wait(self, t_next_s: float) -> Telemetry:
        """Wait for vehicle time ``t_next_s``; checks the link and the stop request."""
        fs = self.mission.failsafes
        tel = self.vehicle.wait_until(t_next_s, timeout_s=fs.link_timeout_s)
        self.tel = tel
        if self._stop:
            raise MissionEnd(Outcome.INTERRUPTED, self.stop_reason("stop requested"), Action.HOLD)
        # The configured timeout decides when the heartbeat's age is known (the backend's
        # link_ok has its own fixed limit).
        if (
            tel.heartbeat_age_s >= fs.link_timeout_s - 1e-9
            if tel.heartbeat_age_s is not None
            else not tel.link_ok
        ):
            self.tel = self._link_lost(tel)
        return self.tel

    def _link_lost(self, tel: Telemetry) -> Telemetry:
        fs = self.mission.failsafes
        was_in_control = self._in_control
        self.vehicle.stop_commanding()
        self._in_control = False
        self.failsafes.append("link_lost")
        prev = self.phase
        self.phase = MissionPhase.LINK_LOST
        self.event(
            f"LINK LOST (no heartbeat for {tel.heartbeat_age_s or 0:.1f}s): stopped commanding, "
            "the autopilot's failsafe is in charge"
        )
        tel = self._wait_for_link(tel)
        self.tel = tel
        self.event(f"LINK RESTORED: mode {tel.mode_name}, armed {tel.armed}")
        act = fs.on_link_restored
        if act is RestoreAction.EXIT:
            raise MissionEnd(Outcome.LINK_LOST, "link was lost; exiting as configured", None)
        if act is not RestoreAction.RESUME:
            raise MissionEnd(Outcome.LINK_LOST, "link was lost", Action(act.value))
        if not was_in_control:
            raise MissionEnd(Outcome.LINK_LOST, "link was lost outside offboard control", None)
        # Resume only from what the autopilot's own failsafe does (PX4: Hold; ArduPilot stops
        # in GUIDED, so its LOITER is the RC pilot's) or our own mode; anything else (RTL,
        # LAND, a pilot's mode) is someone else's decision.
        ardupilot = self.vehicle.autopilot is Autopilot.ARDUPILOT
        own = (Mode.OFFBOARD,) if ardupilot else (Mode.OFFBOARD, Mode.HOLD)
        if not tel.armed or tel.mode not in own:
            raise MissionEnd(
                Outcome.LINK_LOST, f"link restored with mode {tel.mode_name}; not taking it back", None
            )
        self._enter_offboard()
        self.phase = prev
        self.event("resumed offboard control")
        return self.vehicle.telemetry()

    def _wait_for_link(self, tel: Telemetry) -> Telemetry:
        fs = self.mission.failsafes
        while True:
            if self._stop:
                raise MissionEnd(
                    Outcome.INTERRUPTED, self.stop_reason("stop requested while the link was lost"), None
                )
            # Nothing arrives, so vehicle time is the last stamp plus the (estimated) silence.
            now = tel.t_s + (tel.heartbeat_age_s or 0.0)
            tel = self.vehicle.wait_until(now + 0.5, timeout_s=0.5)
            if tel.link_ok and tel.heartbeat_age_s is not None and tel.heartbeat_age_s < 1.5:
                return tel
            if (tel.heartbeat_age_s or 0.0) >= fs.link_restore_wait_s:
                raise MissionEnd(
                    Outcome.LINK_LOST, f"link not restored within {fs.link_restore_wait_s}s", None
                )

    def _check_control(self, tel: Telemetry) -> None:
        if self._in_control and tel.mode is not Mode.OFFBOARD:
            self.failsafes.append("mode_changed")
            raise MissionEnd(
                Outcome.MODE_CHANGED,
                f"mode changed to {tel.mode_name} by someone else; stopped commanding",
                None,
            )

    def _check_rules(self, tel: Telemetry) -> None:
        self._check_battery(tel)
        self._check_geofence(tel)
        self._check_time(tel)

    def _check_battery(self, tel: Telemetry) -> None:
        b = self.mission.battery
        if tel.battery_pct is not None and tel.battery_pct <= b.low_pct:
            self.failsafes.append("low_battery")
            raise MissionEnd(
                Outcome.LOW_BATTERY, f"battery {tel.battery_pct:.0f}% <= {b.low_pct:.0f}%", b.action
            )

    def _check_geofence(self, tel: Telemetry) -> None:
        fence = self.mission.geofence
        if tel.position_ned_m is None or self.fence_center is None:
            return
        if geofence_breached(tel.position_ned_m, self.fence_center, fence):
            n, e, d = tel.position_ned_m
            r = geofence_distance_m((n, e), self.fence_center)
            self.failsafes.append("geofence")
            raise MissionEnd(
                Outcome.GEOFENCE, f"geofence breach ({r:.1f} m from centre, alt {-d:.1f} m)", fence.action
            )

    def _check_time(self, tel: Telemetry) -> None:
        m = self.mission
        if self.t_start_s is not None and tel.t_s - self.t_start_s >= m.max_mission_time_s:
            raise MissionEnd(
                Outcome.MAX_TIME, f"max mission time {m.max_mission_time_s:.0f}s reached", m.end_action
            )

    def command(self, north_m_s: float, east_m_s: float, target_alt_m: float) -> tuple[float, float, float]:
        """Clamp a horizontal velocity to the geofence, add altitude hold, send it."""
        tel = self.tel
        assert tel is not None and tel.position_ned_m is not None
        n, e, d = tel.position_ned_m
        vn, ve = north_m_s, east_m_s
        fence = self.mission.geofence
        if self.fence_center is not None:
            vn, ve = clamp_to_geofence((n, e), (vn, ve), self.fence_center, fence)
        vd = altitude_hold_down_m_s(d, min(target_alt_m, fence.max_altitude_m))
        self._cmd = (vn, ve, vd)
        self.vehicle.set_velocity(vn, ve, vd)
        return self._cmd

    def _enter_offboard(self) -> None:
        tel = self.vehicle.telemetry()
        if tel.position_ned_m is not None:
            self.tel = tel
            self.command(0.0, 0.0, -tel.position_ned_m[2])
        self.vehicle.start_offboard()
        self._in_control = True

    def fly_step(self, tel: Telemetry) -> Telemetry:
        """One navigator step in flight: wait, then check control, battery, fence, time."""
        tel = self.step_wait(tel.t_s + self.dt_s)
        self._check_control(tel)
        self._check_position(tel)
        self._check_rules(tel)
        return tel

    def _check_position(self, tel: Telemetry) -> None:
        # Commanding on a stale position would clamp to the geofence from where the vehicle
        # was, not where it is.
        age = None if tel.position_t_s is None else tel.t_s - tel.position_t_s
        if tel.position_ned_m is None or (age is not None and age > self.mission.failsafes.position_stale_s):
            self.failsafes.append("position_stale")
            raise MissionEnd(
                Outcome.VEHICLE_ERROR, f"position estimate lost ({age or 0:.1f}s old)", Action.HOLD
            )

    def _hold_after_error(self) -> None:
        try:
            if self._in_control:
                self._in_control = False
                self.vehicle.hold()
            else:
                self.vehicle.stop_commanding()
        except Exception:
            self.vehicle.stop_commanding()
