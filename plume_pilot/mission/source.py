"""Arrival and the source estimate, from what a point-source plume offers: upwind of the
source there is no odour, so a vehicle that leaves the plume *upwind* has passed the source.

The parts, each small, in vehicle time (see :class:`plume_pilot.mission.schema.Arrival`):

* :mod:`plume_pilot.mission.wind_frame`: the mean wind direction, so detections can be
  ranked by how far upwind they lie, and the leash (the upwind component of a command cut
  once the vehicle is ``max_upwind_of_last_detection_m`` upwind of the newest detection).
* :mod:`plume_pilot.mission.upwind_edge`: the detections' upwind edge per plume *episode*
  (contact between two exits) and the source estimate from it, with an uncertainty.
* :class:`ArrivalRule`: the state machine: track (navigator, leashed) -> on an upwind exit
  (or no odour for ``lost_s`` after a strong reading; an upwind exit too once the vehicle
  was ``upwind_exit_m`` upwind of the newest detection) return downwind to re-enter (and
  cast crosswind there if nothing) -> after ``min_reentries`` upwind exits in a row whose
  re-entry did not move the edge upwind (and once a young puff was met), optionally a
  confirming pass straight upwind through the estimate (``confirm_pass_m``: odour met on it
  moves the edge, and so the estimate), then fly to the estimate.

Far downwind a meandering plume is patchy: its gaps of clean air are no upwind end. With
``near_level`` the leash, the upwind exit and ``lost_s`` are in force only once (with
``near_hold_s``: only while) a strong reading says the source is near, and with
``confirm_level`` only a re-entry among strong readings confirms the edge; before they
engage, ``far_leash_m`` is a leash of its own (no exit counted).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

from plume_pilot.mission.confirm_pass import pass_waypoints
from plume_pilot.mission.rules import transit_velocity
from plume_pilot.mission.schema import Arrival
from plume_pilot.mission.upwind_edge import SourceEstimate, UpwindEdge
from plume_pilot.mission.wind_frame import Vec2, WindFrame, leash_velocity

# Time kept in hand when the confirming pass gives way to the mission's time limit, s.
_PASS_MARGIN_S = 5.0


class ArrivalPhase(enum.Enum):
    TRACK = "track"  # the navigator flies, leashed
    RETURN = "return"  # left the plume upwind: fly downwind of the edge to re-enter
    SEEK = "seek"  # at the return point without odour: crosswind zigzag there
    PASS = "pass"  # arrival declared: a confirming pass upwind through the estimate
    GOTO = "goto"  # arrival declared: fly to the estimate


class ArrivalRule:
    """See the module docstring. ``step`` returns the velocity to fly (the navigator's,
    leashed, or the rule's own); ``arrived`` says when the vehicle is at the estimate.

    ``estimator(n_reentries, strongest_reading)``, if given, replaces the upwind edge as the
    source estimate (declared, flown to, reported): infotaxis's belief maximum. The edge
    still decides *when* arrival is declared; :meth:`declare` declares it on another
    rule's word (the belief's entropy)."""

    def __init__(
        self, cfg: Arrival, estimator: Callable[[int, float], SourceEstimate | None] | None = None
    ) -> None:
        self.cfg = cfg
        self._estimator = estimator
        self._reason: str | None = None  # why another rule declared arrival
        self._dwell_reason: str | None = None  # why the dwell declared it
        self.frame = WindFrame(cfg.wind_average_s)
        self.edge = UpwindEdge(cfg, self.frame)
        self.phase = ArrivalPhase.TRACK
        self.n_reentries = 0
        self.confirmations = 0
        self.exits = 0  # upwind exits (the leash bound)
        self.last_exit_upwind = False
        self.leashed = False
        self.declared: SourceEstimate | None = None
        self._t_phase_s = 0.0
        self._target: Vec2 | None = None
        self._pass_legs: list[Vec2] = []  # the confirming pass's waypoints after the target
        # Vehicle time by which the flight must end (the mission's time limit; None: none):
        # the confirming pass gives way to the flight to the estimate before it.
        self.deadline_s: float | None = None
        self._arrived = False
        self._t_last_s: float | None = None
        self._misses = 0  # returns in a row that met no odour
        # How far upwind of the newest detection the vehicle has been since it (m).
        self.upwind_since_detection_m = 0.0
        self._t_strong_s: float | None = None  # the newest reading >= near_level
        # The dwell: where along the wind the edge was when it last moved dwell_m upwind
        # (or the dwell began), since when, and the newest reading >= the dwell's level.
        self._dwell_along_m: float | None = None
        self._t_dwell_s = 0.0
        self._t_dwell_strong_s: float | None = None
        self._declared_edge: Vec2 | None = None  # the edge the newest declaration rests on

    def engaged(self, t_s: float) -> bool:
        """Whether the near-source rules (leash, upwind exit, lost) are in force at ``t_s``:
        from the first detection, or once a reading >= ``near_level`` was seen (and, with
        ``near_hold_s``, for that long after the newest such reading)."""
        c = self.cfg
        if c.near_level is None:
            return True
        if self._t_strong_s is None:
            return False
        return c.near_hold_s is None or t_s - self._t_strong_s <= c.near_hold_s

    @property
    def declared_phase(self) -> bool:
        """Arrival is declared (the confirming pass or the flight to the estimate)."""
        return self.phase in (ArrivalPhase.PASS, ArrivalPhase.GOTO)

    def on_detection(self, t_s: float, ne_m: Vec2, reading: float) -> None:
        if self.phase is ArrivalPhase.PASS and self._withdraws(ne_m):
            # Odour well upwind of the edge declared on: the plume was left through its
            # side, not its upwind end. Track on from this detection.
            self.declared, self._dwell_reason, self._target, self._pass_legs = None, None, None, []
            self.confirmations = 0
            self._set(ArrivalPhase.TRACK, t_s)
        if self.phase is ArrivalPhase.PASS:
            # Odour on the pass upwind of the edge: the edge, the estimate and the pass's end
            # move upwind with it (the pass goes on from there, straight upwind).
            before = self.edge.edge()
            self.edge.add(ne_m, reading)
            after = self.edge.edge()
            assert before is not None and after is not None  # PASS: declared on the edge
            if self.frame.along_m(after[:2]) < self.frame.along_m(before[:2]):
                self.declared = self._estimate()
                self._target, self._pass_legs = self._pass_end(), []
            return
        if self.phase is ArrivalPhase.GOTO:
            return
        if self.phase in (ArrivalPhase.RETURN, ArrivalPhase.SEEK):
            self.n_reentries += 1
            self._misses = 0
            self._set(ArrivalPhase.TRACK, t_s)
        self._t_last_s = t_s
        if self.cfg.near_level is not None and reading >= self.cfg.near_level:
            self._t_strong_s = t_s
        if reading >= self._dwell_level:
            self._t_dwell_strong_s = t_s
        self.upwind_since_detection_m = 0.0
        self.edge.add(ne_m, reading)

    def _withdraws(self, ne_m: Vec2) -> bool:
        w, edge = self.cfg.withdraw_m, self._declared_edge
        return w is not None and edge is not None and self.frame.along_m(edge) - self.frame.along_m(ne_m) > w

    @property
    def _dwell_level(self) -> float:
        c = self.cfg
        if c.dwell_level is not None:
            return c.dwell_level
        return c.confirm_level if c.confirm_level is not None else c.odour_level

    def _dwelt(self, t_s: float) -> bool:
        """Whether the dwell has run out (``dwell_s``): engaged, the edge not moved more than
        ``dwell_m`` upwind for that long, and a reading >= the dwell's level within lost_s."""
        c = self.cfg
        if c.dwell_s is None:
            return False
        edge = self.edge.edge()
        if edge is None or not self.engaged(t_s):
            self._dwell_along_m = None
            return False
        along = self.frame.along_m(edge[:2])
        if self._dwell_along_m is None or along < self._dwell_along_m - c.dwell_m:
            self._dwell_along_m, self._t_dwell_s = along, t_s
            return False
        strong = self._t_dwell_strong_s is not None and t_s - self._t_dwell_strong_s <= c.lost_s
        return strong and t_s - self._t_dwell_s >= c.dwell_s

    def _estimate(self) -> SourceEstimate | None:
        if self._estimator is not None:
            est = self._estimator(self.n_reentries, self.edge.strongest)
            if est is not None:
                return est
        return self.edge.estimate(self.n_reentries)

    def estimate(self) -> SourceEstimate | None:
        return self.declared or self._estimate()

    def declare(self, t_s: float, reason: str) -> bool:
        """Declare arrival now (another rule's decision, ``reason``): fly to the estimate.
        False (nothing done) when already declared or there is no estimate yet."""
        if self.declared_phase:
            return False
        est = self._estimate()
        if est is None:
            return False
        self.declared, self._reason = est, reason
        self._target = (est.north_m, est.east_m)
        self._set(ArrivalPhase.GOTO, t_s)
        return True

    def _set(self, phase: ArrivalPhase, t_s: float) -> None:
        self.phase, self._t_phase_s = phase, t_s

    def _exit(self, t_s: float, upwind: bool) -> None:
        """The vehicle left the plume (upwind, or lost it near the source): close the episode,
        judge it, return downwind."""
        c = self.cfg
        edge_before = self.edge.edge(ended_only=True)
        ep = self.edge.end_episode()
        if upwind:
            self.exits += 1
        self.last_exit_upwind = upwind
        if ep is not None and self.n_reentries > 0 and edge_before is not None:
            # A re-entry that did not reach further upwind than the edge (by confirm_m)
            # confirms it, if it ended upwind of the plume; one that did reach further moves
            # the edge: the source is further upwind.
            advanced = self.frame.along_m(edge_before[:2]) - self.frame.along_m(ep[:2])
            if advanced > c.confirm_m:
                self.confirmations = 0
                self.edge.edge_moved()
            elif upwind and c.confirm_level is not None and self.edge.episode_peak < c.confirm_level:
                self.confirmations = 0  # re-entered among weak, old puffs: not the source's end
            elif upwind:
                self.confirmations += 1
        edge = self.edge.edge()
        if (
            self.confirmations >= c.min_reentries
            and self.edge.strongest >= c.odour_level
            and edge is not None
        ):
            self._declare_edge(t_s)
            return
        u = self.frame.downwind or (0.0, 0.0)
        # Back downwind of the edge, on the edge's crosswind line: the plume lies downwind
        # (and is wider further down, so each return in a row that met nothing goes further).
        back = c.return_m * (1 + self._misses)
        assert edge is not None  # step() calls _exit only after a detection
        self._target = (edge[0] + back * u[0], edge[1] + back * u[1])
        self._set(ArrivalPhase.RETURN, t_s)

    def _declare_edge(self, t_s: float) -> None:
        """Arrival at the edge's estimate: the confirming pass (if configured), else fly there."""
        self.declared = self._estimate()
        assert self.declared is not None  # the edge has a detection, so an estimate
        self._target = (self.declared.north_m, self.declared.east_m)
        edge = self.edge.edge()
        assert edge is not None  # as the estimate
        self._declared_edge = (edge[0], edge[1])
        if self.cfg.confirm_pass_m is not None and self.frame.downwind is not None:
            # Through the estimate, then on upwind of it.
            self._pass_legs = pass_waypoints(
                self._target, self._pass_end(), self.frame.downwind, self.cfg.confirm_pass_width_m
            )
            self._set(ArrivalPhase.PASS, t_s)
            return
        self._set(ArrivalPhase.GOTO, t_s)

    def _pass_late(self, t_s: float, pos_ne_m: Vec2) -> bool:
        """Whether the flight back to the estimate (with a margin) would end after
        ``deadline_s``: then the pass ends now."""
        if self.deadline_s is None:
            return False
        e = self._estimate()
        assert e is not None  # the pass follows a declaration on the edge
        back_s = math.hypot(pos_ne_m[0] - e.north_m, pos_ne_m[1] - e.east_m) / self.cfg.goto_speed_m_s
        return t_s + back_s + _PASS_MARGIN_S >= self.deadline_s

    def _pass_end(self) -> Vec2:
        """``confirm_pass_m`` upwind of the estimate on its crosswind line, never further
        than ``max_upwind_of_last_detection_m`` upwind of the edge."""
        c, u, e = self.cfg, self.frame.downwind, self.declared
        assert u is not None and e is not None and c.confirm_pass_m is not None  # see _declare_edge
        beyond_edge_m = min(c.edge_offset_m + c.confirm_pass_m, c.max_upwind_of_last_detection_m)
        n = e.north_m - (beyond_edge_m - c.edge_offset_m) * u[0]
        east = e.east_m - (beyond_edge_m - c.edge_offset_m) * u[1]
        return (n, east)

    def step(self, t_s: float, pos_ne_m: Vec2, nav_vel_ne_m_s: Vec2, wind_ne_m_s: Vec2 | None) -> Vec2:
        """The command for this step (the navigator's ``nav_vel_ne_m_s`` while tracking)."""
        vel = self._step(t_s, pos_ne_m, nav_vel_ne_m_s, wind_ne_m_s)
        return self._far_leash(t_s, pos_ne_m, vel)

    def _far_leash(self, t_s: float, pos_ne_m: Vec2, vel_ne_m_s: Vec2) -> Vec2:
        """``far_leash_m``: the tracking command's upwind component cut that far upwind of
        the newest detection while the near-source rules are not engaged."""
        far, last, down = self.cfg.far_leash_m, self.edge.last_ne_m, self.frame.downwind
        if (
            far is None
            or last is None
            or down is None
            or self.phase is not ArrivalPhase.TRACK
            or self.engaged(t_s)
        ):
            return vel_ne_m_s
        return leash_velocity(pos_ne_m, vel_ne_m_s, last, down, far)[0]

    def _step(self, t_s: float, pos_ne_m: Vec2, nav_vel_ne_m_s: Vec2, wind_ne_m_s: Vec2 | None) -> Vec2:
        c = self.cfg
        self.frame.update(t_s, wind_ne_m_s)
        u = self.frame.downwind
        if self.phase is ArrivalPhase.PASS:
            assert self._target is not None  # set whenever the phase is PASS, GOTO or RETURN
            (vn, ve), dist = transit_velocity(pos_ne_m, self._target, c.goto_speed_m_s)
            going = dist > c.goto_tolerance_m and t_s - self._t_phase_s < c.goto_timeout_s
            if going and not self._pass_late(t_s, pos_ne_m):
                return (vn, ve)
            if self._pass_legs and not self._pass_late(t_s, pos_ne_m):
                self._target = self._pass_legs.pop(0)
                self._set(ArrivalPhase.PASS, t_s)
                return self._step(t_s, pos_ne_m, nav_vel_ne_m_s, wind_ne_m_s)
            # Pass done: the estimate from the edge as it now is (odour on the pass moved it).
            self.declared = self._estimate()
            assert self.declared is not None  # the edge has a detection, so an estimate
            self._target = (self.declared.north_m, self.declared.east_m)
            self._set(ArrivalPhase.GOTO, t_s)
        if self.phase is ArrivalPhase.GOTO:
            assert self._target is not None  # set whenever the phase is PASS, GOTO or RETURN
            (vn, ve), dist = transit_velocity(pos_ne_m, self._target, c.goto_speed_m_s)
            self._arrived = dist <= c.goto_tolerance_m or t_s - self._t_phase_s >= c.goto_timeout_s
            return (vn, ve)
        if u is None or self.edge.last_ne_m is None:
            return nav_vel_ne_m_s
        if self._dwelt(t_s):
            self._dwell_reason = (
                f"the upwind edge moved no more than {c.dwell_m:g} m upwind in {c.dwell_s:g}s "
                f"of readings >= {self._dwell_level:g}"
            )
            self._declare_edge(t_s)
            return self._step(t_s, pos_ne_m, nav_vel_ne_m_s, wind_ne_m_s)
        if self.phase is ArrivalPhase.TRACK and not self.engaged(t_s):
            self.leashed = False
            return nav_vel_ne_m_s
        vel, self.leashed = leash_velocity(
            pos_ne_m, nav_vel_ne_m_s, self.edge.last_ne_m, u, c.max_upwind_of_last_detection_m
        )
        if self.phase is ArrivalPhase.TRACK:
            last = self.edge.last_ne_m
            ahead = self.frame.along_m(last) - self.frame.along_m(pos_ne_m)
            self.upwind_since_detection_m = max(self.upwind_since_detection_m, ahead)
            lost = (
                self.edge.strongest >= c.odour_level
                and t_s - max(self._t_last_s or t_s, self._t_phase_s) >= c.lost_s
            )
            if not (self.leashed or lost):
                return vel
            probed = c.upwind_exit_m is not None and self.upwind_since_detection_m >= c.upwind_exit_m
            self._exit(t_s, upwind=self.leashed or probed)
            if self.declared_phase:
                return self._step(t_s, pos_ne_m, nav_vel_ne_m_s, wind_ne_m_s)
        if self.phase is ArrivalPhase.RETURN:
            assert self._target is not None  # set whenever the phase is PASS, GOTO or RETURN
            (vn, ve), dist = transit_velocity(pos_ne_m, self._target, c.return_speed_m_s)
            if dist > 0.2:
                return (vn, ve)
            self._set(ArrivalPhase.SEEK, t_s)
        # SEEK: crosswind zigzag of growing legs around the return point.
        tau = t_s - self._t_phase_s
        if tau >= c.seek_s:
            self._misses += 1
            self._set(ArrivalPhase.TRACK, t_s)  # hand back to the navigator (still leashed)
            return vel
        return _zigzag(tau, u, c.return_speed_m_s)

    @property
    def arrived(self) -> bool:
        return self._arrived

    def reason(self) -> str:
        e = self.declared
        assert e is not None, "reason() before arrival was declared"
        if self._reason is not None:
            where = f"N {e.north_m:.1f} E {e.east_m:.1f} +- {e.uncertainty_m:.1f} m"
            return f"{self._reason}; source estimate {where}"
        if self._dwell_reason is not None:
            where = f"N {e.north_m:.1f} E {e.east_m:.1f} +- {e.uncertainty_m:.1f} m"
            return f"{self._dwell_reason} ({self.n_reentries} re-entries); source estimate {where}"
        return (
            f"re-entered the plume {self.n_reentries}x and left it upwind without its upwind edge "
            f"moving ({self.confirmations} confirmations); source estimate N {e.north_m:.1f} "
            f"E {e.east_m:.1f} +- {e.uncertainty_m:.1f} m"
        )


def _zigzag(tau_s: float, downwind: Vec2, speed_m_s: float, leg_s: float = 2.0, growth: float = 1.5) -> Vec2:
    """Crosswind legs ``leg_s * growth**k`` alternating sides, the first half length."""
    k, end = 0, leg_s / 2
    while tau_s >= end:
        k += 1
        end += leg_s * growth**k
    side = 1.0 if k % 2 == 0 else -1.0
    return (-side * downwind[1] * speed_m_s, side * downwind[0] * speed_m_s)
