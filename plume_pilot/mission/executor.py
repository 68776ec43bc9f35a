"""The runner that flies one :class:`Mission`: arm, take off, optionally fly to a transit
waypoint, then search the plume with the navigator (N = 1) until a rule ends the flight,
then the end action. Everything is stepped on *vehicle* time.

The runner's parts are public so a mission can be scripted in Python
(``missions/example_script.py``): :class:`MissionRunner` with ``preflight``, ``take_off``,
``transit``, ``search`` (one ``search_step`` per navigator step), ``finish``, and the rules
in :mod:`plume_pilot.mission.rules`.

Failsafes (see :class:`Failsafes`): link lost -> stop commanding, wait, then resume or end
as configured; odour stale -> treated as no detection, warned once; wind missing/invalid
-> hover in place (never fly blind); position stale -> hold; command rejected or the mode
changed by someone else -> stop commanding and hand over (never fight); stop() (Ctrl-C) ->
hold, then end.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from plume_pilot.mission.control import VehicleControl
from plume_pilot.mission.outcome import MissionEnd, MissionResult, Outcome
from plume_pilot.mission.rules import (
    arming_retryable,
    geofence_distance_m,
    transit_velocity,
)
from plume_pilot.mission.sample import MissionPhase, Sample
from plume_pilot.mission.schema import Action, Mission, check_flyable
from plume_pilot.mission.search import PlumeSearch
from plume_pilot.mission.upwind_edge import SourceEstimate
from plume_pilot.vehicle.base import (
    CommandRejected,
    LandedState,
    LinkLost,
    LogWriteFailed,
    Mode,
    Telemetry,
    Vehicle,
    VehicleError,
)


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


class MissionRunner(VehicleControl):
    """Flies one :class:`Mission` on a :class:`Vehicle` (``runner.mission``, ``runner.vehicle``).

    ``on_sample(Sample)`` receives every step (logging); ``on_event(t_s, text)`` every
    status change (terse status lines). ``stop()`` may be called from another thread or a
    signal handler: the runner holds and ends with outcome ``interrupted``. A mission whose
    ``sensor.threshold`` is unset is refused (:class:`plume_common.dataconf.ConfigError`).
    """

    def __init__(
        self,
        mission: Mission,
        vehicle: Vehicle,
        *,
        on_sample: Callable[[Sample], None] | None = None,
        on_event: Callable[[float, str], None] | None = None,
    ) -> None:
        check_flyable(mission)
        super().__init__(mission, vehicle, on_event)
        self.on_sample = on_sample or (lambda s: None)
        self.t_takeoff_s: float | None = None
        self.t_search_s: float | None = None
        self._last_status: tuple | None = None
        self._log_ok = True  # on_sample has not failed
        # Since when the wind estimate has been valid without a break in the search, until
        # it has settled (failsafes.wind_settle_s); then None for good.
        self._wind_valid_since_s: float | None = None
        self._wind_settled = mission.failsafes.wind_settle_s <= 0
        self.plume = PlumeSearch(
            mission, vehicle, event=self.event, warn_once=self.warn_once, failsafes=self.failsafes
        )
        self.navigator, self.detector, self.arrival = (
            self.plume.navigator,
            self.plume.detector,
            self.plume.arrival,
        )

    # The search's results, for the flight summary.
    @property
    def t_first_detection_s(self) -> float | None:
        return self.plume.t_first_detection_s

    @property
    def t_last_detection_s(self) -> float | None:
        return self.plume.t_last_detection_s

    @property
    def peak_odour(self) -> float | None:
        return self.plume.peak_odour

    @property
    def source_estimate(self) -> SourceEstimate | None:
        """The pilot's estimate of the source (the arrival rule's upwind edge)."""
        return self.plume.source_estimate

    @property
    def peak_odour_ned_m(self) -> tuple[float, float, float] | None:
        return self.plume.peak_odour_ned_m

    def record(self, tel: Telemetry, detected: bool) -> None:
        p = tel.position_ned_m or (math.nan,) * 3
        v = tel.velocity_ned_m_s or (math.nan,) * 3
        w = tel.wind_ned_m_s or (math.nan, math.nan)
        s = Sample(
            t_s=tel.t_s,
            phase=self.phase.value,
            nav_phase=self.plume.nav_phase.name,
            pos_t_s=_nan(tel.position_t_s),
            north_m=p[0],
            east_m=p[1],
            down_m=p[2],
            vn_m_s=v[0],
            ve_m_s=v[1],
            vd_m_s=v[2],
            odour=_nan(tel.odour),
            odour_peak=_nan(self.plume.peak),
            odour_age_s=_nan(tel.odour_age_s),
            detected=detected,
            wind_n_m_s=w[0],
            wind_e_m_s=w[1],
            cmd_n_m_s=self._cmd[0],
            cmd_e_m_s=self._cmd[1],
            cmd_d_m_s=self._cmd[2],
            mode=tel.mode_name,
            battery_pct=_nan(tel.battery_pct),
            t_c_s=float(self.navigator.state.t_c_s[0]),
        )
        if self._log_ok:
            try:
                self.on_sample(s)
            except Exception as e:
                # The log is the flight's record: flying on without it is flying blind for
                # whoever reads it afterwards. Stop logging, hold and end (run()).
                self._log_ok = False
                raise LogWriteFailed(f"trajectory log: {type(e).__name__}: {e}") from e
        key = (self.phase, self.plume.nav_phase, int(self.navigator.state.detections[0]), tel.mode_name)
        if key != self._last_status:
            self._last_status = key
            self.event(
                f"{self.phase.value}/{self.plume.nav_phase.name} mode {tel.mode_name} "
                f"N {p[0]:6.1f} E {p[1]:6.1f} alt {-p[2]:4.1f} "
                f"det {int(self.navigator.state.detections[0])} t_c {s.t_c_s:.2f}s"
            )

    # ---- mission stages
    def preflight(self) -> Telemetry:
        """Wait for a position estimate and arm (retrying while the autopilot is not ready)."""
        tel = self.vehicle.telemetry()
        self.tel = tel
        self.t_start_s = tel.t_s
        self.phase = MissionPhase.PREFLIGHT
        tel = self._wait_for_position(tel)
        assert tel.position_ned_m is not None  # _wait_for_position
        if self.fence_center is None:
            self.fence_center = (tel.position_ned_m[0], tel.position_ned_m[1])
        n, e, _ = tel.position_ned_m
        r = geofence_distance_m((n, e), self.fence_center)
        if r > self.mission.geofence.inner_radius_m:
            raise MissionEnd(
                Outcome.GEOFENCE,
                f"vehicle is outside the geofence ({r:.1f} m from centre); not taking off",
                None,
            )
        self._check_transit_in_fence()
        tel = self._arm(tel)
        self.event("armed")
        return tel

    def _check_transit_in_fence(self) -> None:
        # The file's check cannot know a fence centred on the take-off point: a waypoint
        # beyond it could never be reached (the clamp stops the vehicle at the fence), so
        # do not take off for it.
        tr, fence = self.mission.transit, self.mission.geofence
        if tr is None:
            return
        assert self.fence_center is not None  # preflight() set it
        d = geofence_distance_m((tr.north_m, tr.east_m), self.fence_center)
        if d > fence.inner_radius_m:
            raise MissionEnd(
                Outcome.GEOFENCE,
                f"transit waypoint is {d:.1f} m from the geofence centre, beyond radius_m - margin_m "
                f"({fence.inner_radius_m:g} m); not taking off",
                None,
            )

    def _wait_for_position(self, tel: Telemetry) -> Telemetry:
        assert self.t_start_s is not None  # preflight() set it
        while tel.position_ned_m is None:
            tel = self.step_wait(tel.t_s + 0.2)
            if tel.t_s - self.t_start_s > self.mission.failsafes.arm_timeout_s:
                raise MissionEnd(Outcome.VEHICLE_ERROR, "no position estimate", None)
        return tel

    def _arm(self, tel: Telemetry) -> Telemetry:
        fs = self.mission.failsafes
        assert self.t_start_s is not None  # preflight() set it
        # Wait for the autopilot's own pre-arm verdict (SYS_STATUS) before asking, as MAVSDK's
        # health checks do: arming into settling checks is refused and would only be retried.
        # At the timeout, ask anyway so the refusal names the reason.
        if not tel.ready_to_arm:
            self.event("waiting for the autopilot's pre-arm checks")
        while not tel.ready_to_arm and tel.t_s - self.t_start_s <= fs.arm_timeout_s:
            if self._stop:
                raise MissionEnd(
                    Outcome.INTERRUPTED, self.stop_reason("stop requested before take-off"), None
                )
            tel = self.step_wait(tel.t_s + 0.1)
        while True:
            if self._stop:  # never arm after a stop request
                raise MissionEnd(
                    Outcome.INTERRUPTED, self.stop_reason("stop requested before take-off"), None
                )
            try:
                self.vehicle.arm()
                return tel
            except CommandRejected as e:
                if e.command.startswith("set mode"):  # ArduPilot arms in GUIDED: refused
                    self.failsafes.append("offboard_refused")
                    raise MissionEnd(Outcome.COMMAND_REJECTED, str(e), None) from None
                if not arming_retryable(e.result):
                    self.failsafes.append("arming_denied")
                    raise MissionEnd(Outcome.ARMING_DENIED, str(e), None) from None
                if tel.t_s - self.t_start_s > fs.arm_timeout_s:
                    self.failsafes.append("arming_denied")
                    raise MissionEnd(Outcome.ARMING_DENIED, f"{e} for {fs.arm_timeout_s}s", None) from None
                self.warn_once("arm_retry", f"{e}; retrying")
                tel = self.step_wait(tel.t_s + 0.5)

    def take_off(self) -> Telemetry:
        m = self.mission
        self.phase = MissionPhase.TAKEOFF
        tel = self.vehicle.telemetry()
        self.t_takeoff_s = tel.t_s
        if self._stop:  # armed on the ground: the autopilot disarms it by itself
            raise MissionEnd(Outcome.INTERRUPTED, self.stop_reason("stop requested before take-off"), None)
        try:
            self.vehicle.takeoff(m.takeoff_altitude_m)
        except CommandRejected as e:
            raise MissionEnd(Outcome.TAKEOFF_FAILED, str(e), None) from None
        self.event(f"taking off to {m.takeoff_altitude_m:.1f} m")
        tel = self._climb(tel)
        # Someone else changing the mode during take-off (other than the autopilot's own
        # switch to hold once the climb is done) means hands off.
        if tel.mode not in (Mode.TAKEOFF, Mode.HOLD, Mode.OFFBOARD):
            raise MissionEnd(Outcome.MODE_CHANGED, f"mode changed to {tel.mode_name} during take-off", None)
        try:
            self._enter_offboard()
        except CommandRejected as e:
            self.failsafes.append("offboard_refused")
            raise MissionEnd(
                Outcome.COMMAND_REJECTED, f"{e}; leaving the vehicle in {tel.mode_name}", None
            ) from None
        self.event("offboard control")
        return tel

    def _climb(self, tel: Telemetry) -> Telemetry:
        """Wait (recording, checking the rules) until the take-off altitude is reached."""
        m, fs = self.mission, self.mission.failsafes
        t0 = tel.t_s
        # ArduPilot climbs in GUIDED (armed in it, so the heartbeat already shows it): leaving
        # it mid-climb (typically the RC pilot's LOITER) is a takeover, with no grace period.
        guided = tel.mode is Mode.OFFBOARD
        while True:
            tel = self.step_wait(tel.t_s + self.dt_s)
            self.record(tel, False)
            self._check_rules(tel)
            if not tel.armed:
                raise MissionEnd(Outcome.TAKEOFF_FAILED, "vehicle disarmed during take-off", None)
            # A pilot switching to a manual mode mid-climb has taken over (allow the 1 Hz
            # heartbeat a moment to show the take-off mode first).
            if (guided and tel.mode is not Mode.OFFBOARD) or (
                tel.mode in (Mode.MANUAL, Mode.LAND, Mode.RTL) and tel.t_s - t0 > 1.5
            ):
                self.failsafes.append("mode_changed")
                raise MissionEnd(
                    Outcome.MODE_CHANGED, f"mode changed to {tel.mode_name} during take-off", None
                )
            alt = tel.altitude_m or 0.0
            if alt >= m.takeoff_altitude_m - max(0.2, 0.1 * m.takeoff_altitude_m):
                return tel
            if tel.t_s - t0 > fs.takeoff_timeout_s:
                raise MissionEnd(
                    Outcome.TAKEOFF_FAILED, f"altitude {alt:.1f} m after {fs.takeoff_timeout_s}s", Action.LAND
                )

    def transit(self) -> Telemetry:
        tr, tel = self.mission.transit, self.vehicle.telemetry()
        if tr is None:
            return tel
        self.phase = MissionPhase.TRANSIT
        self.event(f"transit to N {tr.north_m:.1f} E {tr.east_m:.1f}")
        while True:
            tel = self.fly_step(tel)
            assert tel.position_ned_m is not None  # fly_step ends the mission without a position
            n, e, _ = tel.position_ned_m
            (vn, ve), dist = transit_velocity((n, e), (tr.north_m, tr.east_m), tr.speed_m_s)
            if dist <= tr.tolerance_m:
                return tel
            self.command(vn, ve, self.mission.search_altitude_m)
            self.record(tel, False)

    # ---- the search
    def search(self) -> Telemetry:
        """Fly the navigator until a rule raises :class:`MissionEnd`."""
        self.phase = MissionPhase.SEARCH
        tel = self.vehicle.telemetry()
        self.t_search_s = tel.t_s
        assert self.t_start_s is not None  # preflight() set it
        self.arrival.deadline_s = self.t_start_s + self.mission.max_mission_time_s
        self.event("searching: waiting for odour")
        t_prev = tel.t_s
        while True:
            tel = self.fly_step(tel)
            self.search_step(tel, t_prev)
            t_prev = tel.t_s

    def search_step(self, tel: Telemetry, t_prev_s: float) -> None:
        """One navigator step: the search decides, wind validity may veto, command, log."""
        fs = self.mission.failsafes
        valid = tel.wind_valid(fs.wind_stale_s, fs.max_wind_m_s)
        if not valid and not self._wind_settled:
            self._wind_valid_since_s = None
        settling = valid and not self._wind_settling_done(tel.t_s)
        wind_ok = valid and not settling
        vn, ve, detected = self.plume.step(
            tel, t_prev_s, tel.wind_ned_m_s if wind_ok and tel.wind_ned_m_s is not None else (0.0, 0.0)
        )
        if settling:
            self.warn_once(
                "wind_settling",
                f"waiting for the wind estimate to settle ({fs.wind_settle_s:g} s valid): holding position",
            )
            self.phase = MissionPhase.WIND_HOLD
            vn, ve = 0.0, 0.0
        elif not wind_ok:
            # Never fly blind: hover in place (still in offboard) until wind is back.
            self.warn_once("wind_missing", "wind estimate missing or invalid: holding position")
            self.phase = MissionPhase.WIND_HOLD
            vn, ve = 0.0, 0.0
        else:
            self.phase = (
                MissionPhase.WIDE_CAST
                if self.plume.wide_casting
                else MissionPhase.SWEEP
                if self.plume.sweeping
                else MissionPhase.SEARCH
            )
        self.command(vn, ve, self.mission.tracking_altitude_m(self.plume.t_first_detection_s is not None))
        self.record(tel, detected)

    def _wind_settling_done(self, t_s: float) -> bool:
        """Called with a valid wind: whether it has now been valid for ``wind_settle_s`` in
        the search without a break (once settled, for good; a break before restarts it)."""
        if self._wind_settled:
            return True
        if self._wind_valid_since_s is None:
            self._wind_valid_since_s = t_s
        if t_s - self._wind_valid_since_s >= self.mission.failsafes.wind_settle_s:
            self._wind_settled = True
            self.event(f"wind estimate settled ({self.mission.failsafes.wind_settle_s:g} s valid)")
        return self._wind_settled

    # ---- the end
    def finish(self, action: Action | None) -> str | None:
        """Perform the end action and wait (vehicle time) for the vehicle to settle."""
        self.phase = MissionPhase.ENDING
        self._in_control = False
        v = self.vehicle
        if action is None:
            v.stop_commanding()
            return None
        {Action.HOLD: v.hold, Action.LAND: v.land, Action.RTL: v.return_to_launch}[action]()
        self.event(f"end action: {action.value}")
        if action is Action.HOLD:
            self.tel = v.telemetry()
            self.record(self.tel, False)
            return action.value
        self._wait_settled()
        return action.value

    def _wait_settled(self) -> None:
        fs = self.mission.failsafes
        tel = self.vehicle.telemetry()
        t0 = tel.t_s
        while tel.t_s - t0 < fs.land_timeout_s:
            tel = self.vehicle.wait_until(tel.t_s + 0.2, timeout_s=fs.link_timeout_s)
            self.tel = tel
            self.record(tel, False)
            if self._stop or not tel.link_ok:
                return
            if not tel.armed or tel.landed is LandedState.ON_GROUND and tel.t_s - t0 > 1.0:
                self.event("landed")
                return
            if tel.mode not in (Mode.LAND, Mode.RTL):
                self.event(f"mode changed to {tel.mode_name} while ending; not waiting")
                return

    def _fly(self) -> MissionEnd:
        """The stages until a rule ends the mission; vehicle failures become an end."""
        try:
            self.preflight()
            self.take_off()
            self.transit()
            self.search()
            raise AssertionError("search returned")  # pragma: no cover
        except MissionEnd as e:
            return e
        except LogWriteFailed as e:
            return self._log_failed(e)
        except LinkLost as e:
            return MissionEnd(Outcome.LINK_LOST, str(e), None)
        except CommandRejected as e:
            return MissionEnd(Outcome.COMMAND_REJECTED, str(e), None)
        except VehicleError as e:
            return MissionEnd(Outcome.VEHICLE_ERROR, str(e), None)
        except Exception:
            # A bug or a local failure (log disk full, a broken status stream): not hidden,
            # but never leave the vehicle in offboard flying the last setpoint.
            self._hold_after_error()
            raise

    def _log_failed(self, e: LogWriteFailed) -> MissionEnd:
        """The flight log (the backend's or on_sample) cannot be written: hold once flying."""
        self._log_ok = False
        reason = f"flight log write failed ({e})"
        self.warn_once("log_write_failed", f"{reason}: holding the vehicle and ending the mission")
        # Before take-off there is nothing to hold: an armed vehicle on the ground disarms by itself.
        action = Action.HOLD if self.t_takeoff_s is not None else None
        return MissionEnd(Outcome.VEHICLE_ERROR, reason, action)

    def run(self) -> MissionResult:
        """The whole mission. Never raises for vehicle behaviour; returns the result. Any
        other error is re-raised after holding (if in offboard control)."""
        ended = self._fly()
        t_end = self.tel.t_s if self.tel else 0.0
        self.event(f"END {ended.outcome}: {ended.reason}")
        action = ended.action
        # Ctrl-C during the end: hold instead of the end action, but never where the end
        # is hands-off (someone else has the vehicle, or the link is gone).
        if self._stop and ended.outcome is not Outcome.INTERRUPTED and action is not None:
            action = Action.HOLD
        done: str | None = None
        try:
            done = self.finish(action)
        except LogWriteFailed as e:
            # The end action was sent (the backend raises it from telemetry/wait, which come
            # after); only the record of its outcome is lost.
            self._log_failed(e)
            done = action.value if action else None
        except VehicleError as e:
            self.event(f"end action {action.value if action else None} failed: {e}")
            self.vehicle.stop_commanding()
        self.phase = MissionPhase.DONE
        return MissionResult(ended.outcome, ended.reason, t_end, done, list(self.failsafes))
