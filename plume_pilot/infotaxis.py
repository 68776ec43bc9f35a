"""Infotaxis (Vergassola, Villermaux & Shraiman, Nature 445, 2007), pure and vectorised over
N fliers, beside the cast-and-surge of ``plume_pilot.navigation``.

Same shape as ``navigation.Navigator``: ``step(t, detected, wind)`` returns the commanded
ground velocity and the phase; time is an input, randomness comes from the per-flier seeds
(``navigation._uniform``), and the counters are the same keys.

* ``WAIT``: at rest until the first detection, as every strategy of the paper.
* From the first detection the flier keeps a belief b(r0) over the source position on a
  grid in the wind frame (``InfotaxisParams``): u along the mean wind the flier has
  measured so far (downwind positive), w across it, centred on the first detection.
  The prior is uniform; the first detection is its first observation.
* Every step updates it (Bayes, with the Poisson hits of the encounter model
  ``infotaxis_model.EncounterModel``, Vergassola's Eq. M1 for R(r | r0)): an onset of
  detection at r multiplies b by 1 - exp(-R(r | r0) dt); a step without detection by
  exp(-R(r | r0) dt); a step still inside a puff (no new hit) by 1. The factors commute,
  so the no-detection factors of a straight leg are applied together when the belief is
  next needed, R taken at the leg's midpoint (legs are ground_speed x decision interval
  = 0.3 m, within a 0.5 m cell); each onset is applied at once, at its own position.
* Every ``decision_interval_s``, and at every onset, the flier chooses among the four
  moves {upwind, downwind, crosswind left, right} of length ground_speed x interval the
  one that lowers the expected entropy of the belief most (Vergassola's Eq. 2):

      Delta S(r -> r') = P_f(r') (-S) + (1 - P_f(r')) [rho_0(r') Delta S_0 + rho_1(r') Delta S_1],

  with S = -sum b ln b, P_f(r') the belief's mass in the cell r' lies in (the source is
  found there), rho_1 = sum b (1 - exp(-R(r' | r0) T)) the chance of a hit during the
  next interval T (rho_0 = 1 - rho_1; the sensor is binary, so "one or more hits"), and
  Delta S_k the entropy change of the belief updated with that outcome. Ties (a belief
  symmetric about the flight line) are broken by a per-flier uniform.
* Velocity: ground_speed along the chosen move (the wind frame fixed at the first
  detection), i.e. not relative to the instantaneous local wind.

Phases out: ``WAIT``, ``IN_PUFF`` while detecting, ``CAST`` otherwise (searching).
Counters: ``detections`` (onsets), ``search_time_s`` (time after the first detection
without detection), ``search_cycles`` (contacts lost: a detection episode ended),
``counter_turns`` (decisions that changed the heading), ``t_c_s`` (the last crossing's
duration); ``casts_begun``/``legs_begun`` their integer counts.

Compiled: with ``compiled=True`` (the experiment runner's choice whenever the kernels are
compiled) the belief's factors, the entropy terms and the choice run in
``plume_pilot._infotaxis_kernel``, within float tolerance of the numpy code here, which
defines them; the pilot (N = 1) flies the numpy code.

Position: the navigator integrates its own commanded velocity (dead reckoning), which is
the flier's position in the experiments (``experiment.env`` flies the command exactly);
flight would give the vehicle's position instead (``position_m`` of :meth:`step`).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from plume_pilot.infotaxis_model import InfotaxisParams
from plume_pilot.navigation import (
    Navigator,
    NavigatorParams,
    NavOutput,
    Phase,
    Strategy,
    _uniform,
    step_inputs,
)

# Moves in the wind frame (du, dw): upwind, downwind, left, right.
_MOVES = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
# Per-flier uniform stream of the tie-break (0 and 1 are the cast's angle and side).
_TIE_STREAM = 2
_TIE_SCALE = 1e-9
# ln of a belief set to zero (``InfotaxisParams.zero_visited``): exp() of it is 0, and it
# never makes a NaN of the log-domain sums (as -inf would of 0 * -inf).
_ZERO_LOG = -1e30


def _entropy_terms(w: np.ndarray, logw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum of weights Z and entropy -sum (w/Z) ln(w/Z) along the last axis."""
    z = w.sum(axis=-1)
    zs = np.maximum(z, 1e-300)
    s = np.log(zs) - np.where(w > 0, w * logw, 0.0).sum(axis=-1) / zs
    return z, s


class InfotaxisNavigator:
    """N fliers flying infotaxis; ``params.infotaxis`` holds the grid, the decision rate and
    the encounter model."""

    def __init__(self, params: NavigatorParams, seeds: np.ndarray, compiled: bool = False) -> None:
        if params.strategy is not Strategy.INFOTAXIS:
            raise ValueError(f"strategy: InfotaxisNavigator flies infotaxis, got {params.strategy.value}")
        self.params = params
        ip: InfotaxisParams = params.infotaxis
        self.seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1).copy()
        # The belief's update and the entropy terms in plume_pilot._infotaxis_kernel
        # (numba; within float tolerance of this module's numpy, which defines them).
        self.compiled = bool(compiled)
        m = ip.model
        self._model_row = np.array(
            [m.diffusivity_m2_s, m.lifetime_s, math.log(m.amplitude_hz), m.sensor_m], dtype=float
        )
        n = self.seeds.size
        self.cell_u, self.cell_w = ip.cell_centres_m()
        g = self.cell_u.size
        z = np.zeros(n)
        self.phase = np.full(n, Phase.WAIT, dtype=np.int8)
        self.in_puff = np.zeros(n, dtype=bool)
        self.active = np.ones(n, dtype=bool)
        self.pos = np.zeros((n, 2))  # dead-reckoned, from where each flier started
        self.wind_sum = np.zeros((n, 2))
        self.n_wind = 0
        self.origin = np.zeros((n, 2))
        self.axis = np.tile([1.0, 0.0], (n, 1))  # downwind unit vector of the belief's frame
        self.wind_speed = z.copy()
        self.log_b = np.zeros((n, g))
        self.heading = np.zeros((n, 2))  # unit move in the wind frame (du, dw)
        self.vel = np.zeros((n, 2))
        self.next_decision_s = z.copy()
        self.leg_start = np.zeros((n, 2))
        self.leg_clean_s = z.copy()
        self.t_onset_s = z.copy()
        self.t_prev_s: float | None = None
        self.decisions = np.zeros(n, dtype=np.int64)
        # The counters, under the names ``navigation.NavigatorState`` gives them.
        self.state = SimpleNamespace(
            search_cycles=z.copy(),
            counter_turns=z.copy(),
            search_time_s=z.copy(),
            detections=np.zeros(n, dtype=np.int64),
            t_c_s=z.copy(),
        )

    @property
    def n(self) -> int:
        return self.seeds.size

    def retire(self, done: np.ndarray) -> None:
        """Stop computing for fliers whose flight has ended (they are commanded to rest)."""
        self.active &= ~np.asarray(done, dtype=bool).reshape(-1)

    # -- frame -----------------------------------------------------------------------------
    def _wind_frame(self, idx: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = xy - self.origin[idx]
        ax = self.axis[idx]
        return d[:, 0] * ax[:, 0] + d[:, 1] * ax[:, 1], -d[:, 0] * ax[:, 1] + d[:, 1] * ax[:, 0]

    def _log_rate(self, idx: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """ln R at wind-frame points (u, w) (shape (k,) or (k, m)) from every cell: (..., G)."""
        v = self.wind_speed[idx].reshape((-1,) + (1,) * u.ndim)
        du = u[..., None] - self.cell_u
        dw = w[..., None] - self.cell_w
        return self.params.infotaxis.model.log_rate(du, dw, v)

    # -- the belief ------------------------------------------------------------------------
    def _flush_clean(self, idx: np.ndarray) -> None:
        """Apply the no-detection factors of the leg flown since the last decision."""
        if self.compiled:
            from plume_pilot import _infotaxis_kernel as ik

            ik.flush_clean(
                idx, self.log_b, self.leg_clean_s, self.leg_start, self.pos, self.origin, self.axis,
                self.wind_speed, self.cell_u, self.cell_w, self._model_row,
            )  # fmt: skip
            return
        has = self.leg_clean_s[idx] > 0
        j = idx[has]
        if j.size:
            mid = 0.5 * (self.leg_start[j] + self.pos[j])
            u, w = self._wind_frame(j, mid)
            self.log_b[j] -= self.leg_clean_s[j, None] * np.exp(self._log_rate(j, u, w))
        self.leg_clean_s[idx] = 0.0
        self.leg_start[idx] = self.pos[idx]

    def _hit(self, idx: np.ndarray, dt_s: float) -> None:
        if self.compiled:
            from plume_pilot import _infotaxis_kernel as ik

            ik.hit(
                idx, float(dt_s), self.log_b, self.pos, self.origin, self.axis, self.wind_speed,
                self.cell_u, self.cell_w, self._model_row,
            )  # fmt: skip
            return
        u, w = self._wind_frame(idx, self.pos[idx])
        r = np.exp(self._log_rate(idx, u, w))
        self.log_b[idx] += np.log(-np.expm1(-np.maximum(r * max(dt_s, 1e-6), 1e-300)))

    def expected_entropy_change(self, idx: np.ndarray) -> np.ndarray:
        """Delta S (k, 4) of each move of fliers ``idx`` (Eq. 2), after applying their leg's
        no-detection factors and renormalising their belief (in the log domain)."""
        ip, p = self.params.infotaxis, self.params
        self._flush_clean(idx)
        step = p.ground_speed_m_s * ip.decision_interval_s
        if self.compiled:
            from plume_pilot import _infotaxis_kernel as ik

            out = np.empty((idx.size, 4))
            ik.expected_entropy_change(
                idx, self.log_b, self.pos, self.origin, self.axis, self.wind_speed, self.cell_u,
                self.cell_w, self._model_row, _MOVES, step, ip.decision_interval_s, 0.5 * ip.cell_m, out,
            )  # fmt: skip
            return out
        lb = self.log_b[idx]
        lb = lb - lb.max(axis=1, keepdims=True)
        self.log_b[idx] = lb  # renormalised in the log domain (the scale is irrelevant)
        b = np.exp(lb)
        b /= b.sum(axis=1, keepdims=True)
        lb = np.log(np.maximum(b, 1e-300))
        _, s = _entropy_terms(b, lb)
        u0, w0 = self._wind_frame(idx, self.pos[idx])
        u = u0[:, None] + step * _MOVES[:, 0]
        w = w0[:, None] + step * _MOVES[:, 1]
        half = 0.5 * ip.cell_m
        found = (np.abs(u[..., None] - self.cell_u) <= half) & (np.abs(w[..., None] - self.cell_w) <= half)
        b3 = b[:, None, :]
        p_f = np.where(found, b3, 0.0).sum(axis=-1)
        rest = np.where(found, 0.0, b3)
        lam_t = np.exp(self._log_rate(idx, u, w)) * ip.decision_interval_s
        miss = np.exp(-lam_t)
        w_hit = rest * (1.0 - miss)
        z_hit, s_hit = _entropy_terms(w_hit, lb[:, None, :] + np.log(np.maximum(-np.expm1(-lam_t), 1e-300)))
        z_miss, s_miss = _entropy_terms(rest * miss, lb[:, None, :] - lam_t)
        z_rest = np.maximum(z_hit + z_miss, 1e-300)
        rho1 = z_hit / z_rest
        s0 = s[:, None]
        return -p_f * s0 + (1.0 - p_f) * (rho1 * (s_hit - s0) + (1.0 - rho1) * (s_miss - s0))

    def _decide(self, idx: np.ndarray, t_s: float) -> None:
        ip, p = self.params.infotaxis, self.params
        d_s = self.expected_entropy_change(idx)
        if self.compiled:
            from plume_pilot import _infotaxis_kernel as ik

            best = np.empty(idx.size, dtype=np.int64)
            ik.best_moves(idx, d_s, self.seeds, self.decisions, _TIE_STREAM, _TIE_SCALE, best)
        else:
            tie = np.stack(
                [_uniform(self.seeds[idx], self.decisions[idx], _TIE_STREAM + 4 * m) for m in range(4)], 1
            )
            best = np.argmin(d_s + _TIE_SCALE * tie, axis=1)
        new = _MOVES[best]
        self.state.counter_turns[idx] += np.any(new != self.heading[idx], axis=1) & (self.decisions[idx] > 0)
        self.heading[idx] = new
        self.decisions[idx] += 1
        self.next_decision_s[idx] = t_s + ip.decision_interval_s
        ax = self.axis[idx]
        perp = np.stack([-ax[:, 1], ax[:, 0]], axis=1)
        self.vel[idx] = p.ground_speed_m_s * (new[:, :1] * ax + new[:, 1:] * perp)

    # -- the step ----------------------------------------------------------------------------
    def step(
        self, t_s: float, detected: np.ndarray, wind_m_s: np.ndarray, position_m: np.ndarray | None = None
    ) -> NavOutput:
        """Advance to ``t_s`` with this step's detections (N,) and local wind (N, 2); the
        position (N, 2), if given, replaces the dead-reckoned one."""
        det, wind, dt = step_inputs(self.n, self.t_prev_s, t_s, detected, wind_m_s)
        self.pos += self.vel * dt
        if position_m is not None:
            self.pos = np.asarray(position_m, dtype=float).reshape(-1, 2).copy()
        self.wind_sum += wind
        self.n_wind += 1
        started = self.phase != Phase.WAIT
        det = det & self.active
        # The interval just ended: searching time, and a clean step's no-detection factor.
        searching = started & ~self.in_puff & self.active
        st = self.state
        st.search_time_s += np.where(searching, dt, 0.0)
        self.leg_clean_s += np.where(started & ~det & self.active, dt, 0.0)

        onset = det & ~self.in_puff
        left = ~det & self.in_puff
        st.detections += onset
        st.t_c_s[left] = t_s - self.t_onset_s[left]
        st.search_cycles += left & started
        self.t_onset_s = np.where(onset, t_s, self.t_onset_s)
        self.in_puff = det

        first = np.nonzero(onset & ~started)[0]
        if first.size:
            self._begin(first)
        if self.params.infotaxis.zero_visited:
            self._zero_here(np.nonzero(self.active & (self.phase != Phase.WAIT))[0])
        hit = np.nonzero(onset)[0]
        if hit.size:
            self._hit(hit, dt if dt > 0 else self.params.infotaxis.decision_interval_s)
        due = self.active & (self.phase != Phase.WAIT) & (onset | (t_s >= self.next_decision_s - 1e-9))
        idx = np.nonzero(due)[0]
        if idx.size:
            self._decide(idx, t_s)
        self.phase = np.where(self.phase == Phase.WAIT, Phase.WAIT, np.where(det, Phase.IN_PUFF, Phase.CAST))
        self.phase = self.phase.astype(np.int8)
        self.t_prev_s = t_s
        vel = np.where(((self.phase != Phase.WAIT) & self.active)[:, None], self.vel, 0.0)
        return NavOutput(velocity_m_s=vel, phase=self.phase.copy())

    def _zero_here(self, idx: np.ndarray) -> None:
        """The source is not in the cell each flier stands in: its belief there goes to zero
        (a finite floor in the log domain, so that sums and maxima stay finite)."""
        if idx.size == 0:
            return
        half = 0.5 * self.params.infotaxis.cell_m
        u, w = self._wind_frame(idx, self.pos[idx])
        here = (np.abs(u[:, None] - self.cell_u) <= half) & (np.abs(w[:, None] - self.cell_w) <= half)
        self.log_b[idx] = np.where(here, _ZERO_LOG, self.log_b[idx])

    def _begin(self, idx: np.ndarray) -> None:
        """The first detection: the belief's frame (origin here, axis along the mean wind
        measured so far) and its uniform prior."""
        mean = self.wind_sum[idx] / self.n_wind
        speed = np.hypot(mean[:, 0], mean[:, 1])
        calm = speed <= self.params.min_wind_m_s
        self.axis[idx] = np.where(calm[:, None], [1.0, 0.0], mean / np.where(calm, 1.0, speed)[:, None])
        self.wind_speed[idx] = np.where(calm, self.params.min_wind_m_s, speed)
        self.origin[idx] = self.pos[idx]
        self.leg_start[idx] = self.pos[idx]
        self.leg_clean_s[idx] = 0.0
        self.log_b[idx] = 0.0
        self.phase[idx] = Phase.IN_PUFF

    # -- the belief, read (flight: the source estimate and the entropy arrival rule) --------
    def belief(self, i: int = 0) -> np.ndarray | None:
        """Flier ``i``'s belief over the cells (G,), normalised, with the no-detection factors
        of the leg flown since its last decision applied (without changing its state, so
        reading it never changes the flight); None before its first detection."""
        if self.phase[i] == Phase.WAIT:
            return None
        lb = self.log_b[i].copy()
        if self.leg_clean_s[i] > 0:
            j = np.array([i])
            u, w = self._wind_frame(j, 0.5 * (self.leg_start[j] + self.pos[j]))
            lb -= self.leg_clean_s[i] * np.exp(self._log_rate(j, u, w)[0])
        b = np.exp(lb - lb.max())
        return b / b.sum()

    def cell_positions_m(self, i: int = 0) -> np.ndarray:
        """The cells' centres (G, 2) in the frame of the position and wind inputs."""
        ax = self.axis[i]
        perp = np.array([-ax[1], ax[0]])
        return self.origin[i] + self.cell_u[:, None] * ax + self.cell_w[:, None] * perp

    def entropy_bits(self, i: int = 0) -> float | None:
        """Shannon entropy of flier ``i``'s belief, bits; None before its first detection."""
        b = self.belief(i)
        if b is None:
            return None
        nz = b[b > 0]
        return float(-(nz * np.log2(nz)).sum())

    def counters(self) -> dict[str, np.ndarray]:
        out = {k: v.copy() for k, v in vars(self.state).items()}
        out["casts_begun"] = self.state.search_cycles.astype(np.int64)
        out["legs_begun"] = self.state.counter_turns.astype(np.int64)
        return out


def make_navigator(
    params: NavigatorParams, seeds: np.ndarray, compiled: bool = False
) -> Navigator | InfotaxisNavigator:
    """The navigator of ``params.strategy``: infotaxis here (``compiled``: its belief and
    decision in the numba twin), the cast-and-surge family's ``navigation.Navigator`` otherwise."""
    if params.strategy is Strategy.INFOTAXIS:
        return InfotaxisNavigator(params, seeds, compiled)
    return Navigator(params, seeds)
