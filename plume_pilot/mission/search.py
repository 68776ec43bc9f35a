"""The plume search's decisions, one navigator step at a time, each concern its own small
part: the odour sensor (freshness, peak since the last step, detection), the navigator,
the source estimate and arrival (:mod:`plume_pilot.mission.source`: leash, return
downwind, re-entries, fly to the estimate), plume lost and wide cast. Wind validity, commanding
(geofence clamp, altitude hold) and logging are the runner's."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from plume_pilot.detector import OdourDetector
from plume_pilot.infotaxis import InfotaxisNavigator, make_navigator
from plume_pilot.mission.belief import belief_estimate
from plume_pilot.mission.outcome import MissionEnd, Outcome
from plume_pilot.mission.rules import PlumeLostRule, line_hold_velocity
from plume_pilot.mission.schema import Action, Mission
from plume_pilot.mission.source import ArrivalPhase, ArrivalRule
from plume_pilot.mission.sweep import CrosswindSweep
from plume_pilot.mission.upwind_edge import SourceEstimate
from plume_pilot.navigation import Phase
from plume_pilot.vehicle.base import Telemetry, Vehicle

Vec2 = tuple[float, float]
# The navigator's phases that fly upwind (the line hold applies to them).
_UPWIND = (Phase.IN_PUFF, Phase.SURGE)


class PlumeSearch:
    """The search's state and rules. ``event(text)`` reports, ``warn_once(key, text)`` warns;
    ``failsafes`` is the runner's list, appended to when the plume is lost."""

    def __init__(
        self,
        mission: Mission,
        vehicle: Vehicle,
        *,
        event: Callable[[str], None],
        warn_once: Callable[[str, str], None],
        failsafes: list[str],
    ) -> None:
        self.mission, self.vehicle = mission, vehicle
        self.event, self.warn_once, self.failsafes = event, warn_once, failsafes
        s = mission.strategy
        rng = np.random.default_rng(s.seed)
        self.navigator = make_navigator(s.navigator, rng.integers(0, 2**63, size=1, dtype=np.uint64))
        self.detector = OdourDetector(mission.sensor)
        self.arrival = ArrivalRule(mission.arrival, self._belief_estimate)
        self.plume_lost = PlumeLostRule(mission.plume_lost)
        self.t_first_detection_s: float | None = None
        self.t_last_detection_s: float | None = None
        # The strongest reading and where it was read (the estimate is the arrival rule's).
        self.peak_odour: float | None = None
        self.peak_odour_ned_m: tuple[float, float, float] | None = None
        self.nav_phase = Phase.WAIT
        self.peak: float | None = None  # the reading the last detection decision used
        # A detection made while the sensor is in odour now (sense()): what the navigator and
        # the arrival rule read; the detection itself is the runner's to log.
        self.in_odour_now = False
        self._line_anchor: tuple[float, float] | None = None  # the newest detection (north, east)
        self.sweep: CrosswindSweep | None = None  # begun at the search's first step

    @property
    def sweeping(self) -> bool:
        """Sweeping for the plume: a sweep is configured and nothing was detected yet."""
        return self.mission.search.sweep is not None and (
            self.t_first_detection_s is None or self.plume_lost.sweeping
        )

    def _sweep_velocity(self, t_s: float, pos_ne_m: tuple[float, float]) -> tuple[float, float]:
        if self.sweep is None:
            assert self.mission.search.sweep is not None  # self.sweeping
            self.sweep = CrosswindSweep(self.mission.search.sweep, pos_ne_m, t_s)
            self.event("sweeping crosswind for the plume")
        return self.sweep.velocity(t_s, pos_ne_m, self.arrival.frame.downwind)

    @property
    def wide_casting(self) -> bool:
        return self.plume_lost.wide is not None

    def step(self, tel: Telemetry, t_prev_s: float, wind: tuple[float, float]) -> tuple[float, float, bool]:
        """One step: the horizontal velocity (north, east) to fly and whether odour was
        detected; raises :class:`MissionEnd` on arrival or when the plume is lost for good."""
        t = tel.t_s
        before = self.arrival.phase
        peak, detected = self.sense(tel, t_prev_s)
        ned = tel.position_ned_m
        assert ned is not None  # fly_step ends the mission without a position
        pos = (ned[0], ned[1])
        vn, ve = self.navigate(t, self.in_odour_now, wind, pos)
        if detected:
            assert peak is not None  # a detection has a reading
            self._on_detection(t, ned, peak)
            self._line_anchor = pos
        s = self.mission.strategy
        if s.line_hold_gain_per_s > 0 and self._line_anchor is not None and self.nav_phase in _UPWIND:
            vn, ve = line_hold_velocity(
                pos, (vn, ve), self._line_anchor, s.line_hold_gain_per_s, s.line_hold_max_m_s
            )
        if not self.arrival.declared_phase:
            self._check_plume_lost(t, pos)
        if self.wide_casting:
            self.arrival.frame.update(t, wind)
            vn, ve = self._wide_cast(t, wind)
        else:
            self._check_entropy(t)
            vn, ve = self.arrival.step(t, pos, (vn, ve), wind)
            if self.arrival.phase is not before:
                self.event(self._phase_text(before))
            if self.sweeping:
                vn, ve = self._sweep_velocity(t, pos)
        if self.arrival.arrived:
            raise MissionEnd(Outcome.ARRIVED, self.arrival.reason(), self.mission.end_action)
        return vn, ve, detected

    @property
    def source_estimate(self) -> SourceEstimate | None:
        return self.arrival.estimate()

    def _phase_text(self, before: ArrivalPhase) -> str:
        a, p = self.arrival, self.arrival.phase
        if p is ArrivalPhase.RETURN:
            how = "left the plume upwind" if a.last_exit_upwind else f"no odour for {a.cfg.lost_s:g}s"
            return f"{how} ({a.confirmations} confirmations): returning downwind"
        if p is ArrivalPhase.PASS:
            e = a.declared
            assert e is not None  # PASS and GOTO follow a declaration
            return f"arrival: confirming pass upwind through the estimate N {e.north_m:.1f} E {e.east_m:.1f}"
        if p is ArrivalPhase.GOTO:
            e = a.declared
            assert e is not None  # PASS and GOTO follow a declaration
            return f"arrival: flying to the source estimate N {e.north_m:.1f} E {e.east_m:.1f}"
        if before is ArrivalPhase.PASS and p is ArrivalPhase.TRACK:
            return f"arrival withdrawn: odour over {a.cfg.withdraw_m:g} m upwind of the edge it rested on"
        if before in (ArrivalPhase.RETURN, ArrivalPhase.SEEK) and p is ArrivalPhase.TRACK:
            return f"re-entered the plume ({a.n_reentries})" if a.n_reentries else "back to the navigator"
        return f"arrival rule: {p.value}"

    def sense(self, tel: Telemetry, t_prev_s: float) -> tuple[float | None, bool]:
        """The strongest fresh reading since the previous step (a puff between two steps
        counts) and whether the detector calls it a detection. A stale or missing reading is
        none (warned once)."""
        if tel.odour is None or not self.detector.is_fresh(tel.odour_age_s):
            self.warn_once("odour_stale", "odour readings stale or missing: treated as no detection")
            peak = None
        else:
            # A lagged sensor is compensated from its derivative, which a peak hold would
            # distort: it gets the newest reading.
            peak = None if self.detector.params.compensates else self.vehicle.odour_peak_since(t_prev_s)
            if peak is None:
                peak = tel.odour
        reading = np.array([math.nan if peak is None else peak])
        detected = bool(self.detector.update(reading, t_s=tel.t_s)[0])
        c = float(self.detector.compensated[0])
        peak = None if math.isnan(c) else c
        self.peak = peak
        # A slow sensor's tail is a detection but no odour here: a navigator surging on it flies
        # upwind on air it left seconds ago (MOX searches, training seeds 5800-5847, median
        # time in puff: 60 % on the detections, 10 % on the present concentration, 6 % in
        # truth). For a sensor whose decay is not inverted, in_odour() is the compensated
        # reading at the threshold, which every detection has: this is the detection itself.
        self.in_odour_now = detected and bool(self.detector.in_odour()[0])
        return peak, detected

    def navigate(
        self, t_s: float, detected: bool, wind: tuple[float, float], pos_ne_m: Vec2 | None = None
    ) -> tuple[float, float]:
        """The navigator's velocity; infotaxis also gets the vehicle's position (its belief
        is updated where the vehicle is, not where its commands would have taken it)."""
        args = (t_s, np.array([detected]), np.array([wind], dtype=float))
        if isinstance(self.navigator, InfotaxisNavigator) and pos_ne_m is not None:
            out = self.navigator.step(*args, position_m=np.array([pos_ne_m], dtype=float))
        else:
            out = self.navigator.step(*args)
        self.nav_phase = Phase(int(out.phase[0]))
        return float(out.velocity_m_s[0, 0]), float(out.velocity_m_s[0, 1])

    def _belief_estimate(self, n_reentries: int, odour: float) -> SourceEstimate | None:
        """Infotaxis: the source estimate is its belief's maximum (None: the arrival rule's
        own, the detections' upwind edge)."""
        if not isinstance(self.navigator, InfotaxisNavigator):
            return None
        return belief_estimate(self.navigator, n_reentries, odour)

    def _check_entropy(self, t_s: float) -> None:
        """Infotaxis with ``arrival.max_entropy_bits``: arrival once the belief's entropy is
        at most that (the flight then goes to the belief's maximum)."""
        limit = self.mission.arrival.max_entropy_bits
        if limit is None or not isinstance(self.navigator, InfotaxisNavigator) or self.arrival.declared_phase:
            return
        s_bits = self.navigator.entropy_bits(0)
        if s_bits is not None and s_bits <= limit:
            # The phase change (to the flight to the estimate) is reported by step().
            self.arrival.declare(t_s, f"belief entropy {s_bits:.2f} bits <= max_entropy_bits {limit:g}")

    def _on_detection(self, t_s: float, ned_m: tuple[float, float, float], peak: float) -> None:
        if self.peak_odour is None or peak > self.peak_odour:
            self.peak_odour, self.peak_odour_ned_m = float(peak), ned_m
        # The arrival rule locates odour: it hears of a detection only while the sensor is in
        # odour now, with the concentration it is in (a slow sensor's decay inverted:
        # OdourDetector.present), not of a slow sensor's tail metres on.
        if self.in_odour_now:
            here = float(self.detector.present[0])
            self.arrival.on_detection(t_s, (ned_m[0], ned_m[1]), here)
        if self.t_first_detection_s is None:
            self.t_first_detection_s = t_s
        self.t_last_detection_s = t_s
        if self.plume_lost.reacquired():
            self.event("plume re-acquired")

    def _check_plume_lost(self, t_s: float, pos_ne_m: tuple[float, float]) -> None:
        lost_for = self.plume_lost.lost_for_s(t_s, self.t_last_detection_s)
        if lost_for is None:
            return
        self.failsafes.append("plume_lost")
        if self.plume_lost.start_wide_cast(t_s):
            if self.plume_lost.sweeping:
                # From the newest detection: the source lies upwind of every detection, but
                # not necessarily of a vehicle that has flown on upwind without odour.
                origin = self._line_anchor or pos_ne_m
                near = self.mission.arrival.near_level is not None and self.arrival.engaged(t_s)
                assert self.mission.search.sweep is not None  # the schema: action sweep needs it
                self.sweep = CrosswindSweep(
                    self.mission.search.sweep, origin, t_s, upwind=not near, **self._sweep_bounds(origin)
                )
                how = "downwind (near the source)" if near else "upwind"
                self.event(f"plume lost for {lost_for:.0f}s: sweeping crosswind again, advancing {how}")
            else:
                self.event(f"plume lost for {lost_for:.0f}s: wide casting")
            return
        raise MissionEnd(
            Outcome.PLUME_LOST,
            f"no detection for {lost_for:.0f}s",
            Action(self.mission.plume_lost.action.value),
        )

    def _sweep_bounds(self, origin_ne_m: tuple[float, float]) -> dict:
        """The plume-lost sweep's turning points as advances from ``origin_ne_m`` (upwind +):
        ``sweep_upwind_limit_m`` beyond the most upwind detection, ``sweep_downwind_limit_m``
        downwind of the origin (the newest detection)."""
        pl = self.mission.plume_lost
        up = pl.sweep_upwind_limit_m
        edge = self.arrival.edge.edge()
        if up is not None and edge is not None:
            frame = self.arrival.frame
            up += frame.along_m(origin_ne_m) - frame.along_m((edge[0], edge[1]))
        return {"upwind_max_m": up, "downwind_max_m": pl.sweep_downwind_limit_m}

    def _wide_cast(self, t_s: float, wind: tuple[float, float]) -> tuple[float, float]:
        wide, cfg = self.plume_lost.wide, self.mission.plume_lost.wide_cast
        assert wide is not None  # called only while wide casting
        if wide.expired(t_s):
            raise MissionEnd(Outcome.PLUME_LOST, f"wide cast found nothing in {cfg.max_s}s", cfg.then)
        return wide.velocity(t_s, wind)
