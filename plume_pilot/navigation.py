"""Cast-and-surge navigation of Liberzon et al. (2018), pure and vectorised over N fliers.

The navigator is a state machine with explicit state: ``Navigator.step(t, detected, wind)``
returns the commanded ground velocity. No I/O, no clock, no global random state: time is an
input and randomness comes from per-flier seeds, so flier ``i`` gets the same numbers
whether it flies alone or among a thousand.

Strategy ("puff crossing time", the paper's flow chart, Fig. 3):

* ``WAIT``: at rest until the first detection ("A flier starts moving if an odor patch at
  concentration above a detectable threshold crosses its initial position").
* ``IN_PUFF``: while odour is detected, fly upwind, i.e. at 180 deg to the instantaneous
  local wind ("At every instant an odor patch is detected, the navigator moves upwind"),
  and time the crossing.
* ``SURGE``: after leaving the puff keep flying upwind for t_c, the duration of the
  crossing just completed ("The upwind continues for t_c"). *Choice:* the surge is timed
  from the moment the flier leaves the puff, because the paper measures t_c as the time
  "to cross the last odor patch", which is only known once the patch has been left.
* ``CAST``: "If no new odor is detected within t_c, the counter-turning starts. Each
  counter-turn motion lasts for t_c", at an angle alpha to the upwind direction drawn
  uniformly in [alpha_min, alpha_max]; "The angles are kept constant during the
  counter-turns within the same cycle (until the next crossing event)". *Choice:* legs
  alternate sides every leg (a zigzag: "counter-turning"), the first side is random.
* Any new detection ends the cycle, and the next crossing gives a new t_c.

Internal-counter baseline (the paper's Fig. 8): the same upwind surge of t_c, but
counter-turn legs of fixed duration ``counter_s`` instead of t_c.

Counters per flier: ``search_cycles`` (casting episodes begun), ``counter_turns`` (cast legs
begun, each one a turn), ``search_time_s`` ("an accumulated time between the upwind flight
portions", i.e. time spent casting).

Time resolution: detection is sampled at the step times. A crossing that starts at
``t_on`` (first detecting step) and ends at ``t_off`` (first non-detecting step) lasts
``t_c = t_off - t_on``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

# Tolerance on time comparisons, so that a boundary falling on a step is not lost to rounding
# of t accumulated as k * dt.
_EPS_S = 1e-9


class Phase(enum.IntEnum):
    WAIT = 0
    IN_PUFF = 1
    SURGE = 2
    CAST = 3


class Strategy(enum.Enum):
    CROSSING_TIME = "crossing_time"
    INTERNAL_COUNTER = "internal_counter"


@dataclass(frozen=True)
class NavigatorParams:
    """Parameters of the strategy. Angles in degrees."""

    strategy: Strategy = Strategy.CROSSING_TIME
    ground_speed_m_s: float = 0.3
    alpha_min_deg: float = 30.0
    alpha_max_deg: float = 120.0
    # Leg duration for the internal-counter strategy, s.
    counter_s: float = 1.0
    # Below this wind speed the upwind direction is undefined and the flier holds.
    min_wind_m_s: float = 1e-6

    def __post_init__(self) -> None:
        if isinstance(self.strategy, str):
            try:
                object.__setattr__(self, "strategy", Strategy(self.strategy))
            except ValueError:
                raise ValueError(
                    f"strategy: must be one of {[s.value for s in Strategy]}, got {self.strategy!r}"
                ) from None
        if not (math.isfinite(self.ground_speed_m_s) and self.ground_speed_m_s > 0):
            raise ValueError(f"ground_speed_m_s: must be > 0, got {self.ground_speed_m_s}")
        if not 0 <= self.alpha_min_deg <= self.alpha_max_deg <= 180:
            raise ValueError(
                "alpha_min_deg/alpha_max_deg: need 0 <= alpha_min <= alpha_max <= 180, got "
                f"{self.alpha_min_deg}, {self.alpha_max_deg}"
            )
        if not (math.isfinite(self.counter_s) and self.counter_s > 0):
            raise ValueError(f"counter_s: must be > 0, got {self.counter_s}")
        if not self.min_wind_m_s >= 0:
            raise ValueError(f"min_wind_m_s: must be >= 0, got {self.min_wind_m_s}")


@dataclass
class NavigatorState:
    """Per-flier state, arrays of shape (N,)."""

    seeds: np.ndarray
    phase: np.ndarray
    in_puff: np.ndarray
    t_onset_s: np.ndarray
    t_c_s: np.ndarray
    surge_end_s: np.ndarray
    alpha_rad: np.ndarray
    first_side: np.ndarray
    legs_done: np.ndarray
    search_cycles: np.ndarray
    counter_turns: np.ndarray
    search_time_s: np.ndarray
    detections: np.ndarray
    t_prev_s: float | None = None

    @classmethod
    def new(cls, seeds: np.ndarray) -> NavigatorState:
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        n = seeds.size
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        return cls(
            seeds=seeds.copy(), phase=np.full(n, Phase.WAIT, dtype=np.int8),
            in_puff=np.zeros(n, dtype=bool), t_onset_s=z.copy(), t_c_s=z.copy(),
            surge_end_s=z.copy(), alpha_rad=z.copy(), first_side=np.ones(n),
            legs_done=zi.copy(), search_cycles=zi.copy(), counter_turns=zi.copy(),
            search_time_s=z.copy(), detections=zi.copy(),
        )


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """Counter-based hash: per-flier random numbers independent of the batch."""
    with np.errstate(over="ignore"):
        z = x + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _uniform(seeds: np.ndarray, counter: np.ndarray, stream: int) -> np.ndarray:
    """Uniform [0, 1) from (seed, counter, stream)."""
    with np.errstate(over="ignore"):
        key = _splitmix64(seeds ^ _splitmix64(counter.astype(np.uint64) * np.uint64(4) + np.uint64(stream)))
    return (key >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


@dataclass(frozen=True)
class NavOutput:
    """Commanded ground velocity, m/s, shape (N, 2), in the frame of the wind input; and
    the phase of each flier after the step, shape (N,)."""

    velocity_m_s: np.ndarray
    phase: np.ndarray


class Navigator:
    """N fliers following one strategy.

    ``seeds`` (N,) are per-flier integers that fix each flier's angles and sides; draw
    them from an injected ``numpy.random.Generator`` with :func:`flier_seeds`.
    """

    def __init__(self, params: NavigatorParams, seeds: np.ndarray) -> None:
        self.params = params
        self.state = NavigatorState.new(seeds)

    @property
    def n(self) -> int:
        return self.state.seeds.size

    def step(self, t_s: float, detected: np.ndarray, wind_m_s: np.ndarray) -> NavOutput:
        """Advance to time ``t_s`` with this step's detections (N,) and local wind (N, 2)."""
        st, p = self.state, self.params
        det = np.asarray(detected, dtype=bool).reshape(-1)
        wind = np.asarray(wind_m_s, dtype=float).reshape(-1, 2)
        if det.size != self.n or wind.shape[0] != self.n:
            raise ValueError(f"expected {self.n} fliers, got detected {det.shape}, wind {wind.shape}")
        if st.t_prev_s is not None and t_s < st.t_prev_s:
            raise ValueError(f"time went backwards: {t_s} < {st.t_prev_s}")
        dt = 0.0 if st.t_prev_s is None else t_s - st.t_prev_s

        # Time spent casting during the interval just ended counts as search time.
        st.search_time_s += np.where(st.phase == Phase.CAST, dt, 0.0)

        onset = det & ~st.in_puff
        left = ~det & st.in_puff
        st.t_onset_s = np.where(onset, t_s, st.t_onset_s)
        st.detections += onset
        t_c = t_s - st.t_onset_s
        st.t_c_s = np.where(left, t_c, st.t_c_s)
        st.surge_end_s = np.where(left, t_s + t_c, st.surge_end_s)
        st.in_puff = det

        phase = st.phase.copy()
        phase[det] = Phase.IN_PUFF
        surging = ~det & (st.phase != Phase.WAIT) & (left | (st.phase == Phase.SURGE))
        phase[surging] = Phase.SURGE
        # Surge over without a new detection: a search cycle begins.
        start_cast = surging & (t_s >= st.surge_end_s - _EPS_S)
        if start_cast.any():
            idx = np.nonzero(start_cast)[0]
            cyc = st.search_cycles[idx]
            u_a = _uniform(st.seeds[idx], cyc, 0)
            u_s = _uniform(st.seeds[idx], cyc, 1)
            lo, hi = math.radians(p.alpha_min_deg), math.radians(p.alpha_max_deg)
            st.alpha_rad[idx] = lo + (hi - lo) * u_a
            st.first_side[idx] = np.where(u_s < 0.5, -1.0, 1.0)
            st.search_cycles[idx] += 1
            st.legs_done[idx] = 0
            phase[idx] = Phase.CAST
        casting = phase == Phase.CAST
        leg_s = st.t_c_s if p.strategy is Strategy.CROSSING_TIME else np.full(self.n, p.counter_s)
        # A zero-length crossing cannot happen (t_c >= one step), but guard the division.
        leg_s = np.maximum(leg_s, 1e-9)
        leg = np.where(casting, np.floor((t_s - st.surge_end_s + _EPS_S) / leg_s), 0).astype(np.int64)
        leg = np.maximum(leg, 0)
        new_legs = np.where(casting, leg + 1 - st.legs_done, 0)
        st.counter_turns += np.maximum(new_legs, 0)
        st.legs_done = np.where(casting, np.maximum(st.legs_done, leg + 1), st.legs_done)
        st.phase = phase
        st.t_prev_s = t_s

        # Headings relative to the local wind: upwind is -wind; a cast leg rotates it by
        # +-alpha, alternating every leg.
        speed = np.hypot(wind[:, 0], wind[:, 1])
        calm = speed <= p.min_wind_m_s
        up = -wind / np.where(calm, 1.0, speed)[:, None]
        side = st.first_side * np.where(leg % 2 == 0, 1.0, -1.0)
        ang = np.where(casting, side * st.alpha_rad, 0.0)
        c, s = np.cos(ang), np.sin(ang)
        head = np.stack([c * up[:, 0] - s * up[:, 1], s * up[:, 0] + c * up[:, 1]], axis=1)
        moving = (phase != Phase.WAIT) & ~calm
        vel = np.where(moving[:, None], head * p.ground_speed_m_s, 0.0)
        return NavOutput(velocity_m_s=vel, phase=phase.copy())

    def counters(self) -> dict[str, np.ndarray]:
        st = self.state
        return {
            "search_cycles": st.search_cycles.copy(),
            "counter_turns": st.counter_turns.copy(),
            "search_time_s": st.search_time_s.copy(),
            "detections": st.detections.copy(),
            "t_c_s": st.t_c_s.copy(),
        }


def flier_seeds(rng: np.random.Generator, n: int) -> np.ndarray:
    """Per-flier seeds drawn from an injected generator."""
    return rng.integers(0, 2**63, size=n, dtype=np.uint64)
