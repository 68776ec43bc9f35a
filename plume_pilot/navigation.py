"""Cast-and-surge navigation of Liberzon et al. (2018), pure and vectorised over N fliers.

The navigator is a state machine with explicit state: ``Navigator.step(t, detected, wind)``
returns the commanded ground velocity. No I/O, no clock, no global random state: time is an
input and randomness comes from per-flier seeds, so flier ``i`` gets the same numbers
whether it flies alone or among a thousand. Step times need not be evenly spaced (a live
10 Hz loop jitters): every duration below is measured on the step times themselves.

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

Cast variants (``NavigatorParams.cast``), all with the same surge, angles and sides; only
the leg durations differ (``base`` is t_c, or ``counter_s`` for the internal counter):

* ``paper`` (default): every leg lasts ``base``, the first one starting where the surge
  ended: the literal reading of "Each counter-turn motion lasts for t_c". The zigzag lies
  on one side of the surge line.
* ``centred``: the first leg lasts ``base / 2``, the others ``base``, so the zigzag
  straddles the surge line (the point where the plume was lost) instead of lying beside it.
* ``expanding``: leg ``k`` (from 0) lasts ``base * cast_growth**k``: each leg is longer
  than the last by the factor ``cast_growth``, a widening search around the loss point.

Legs are exact: each leg ends at the first step at which *its own* elapsed time reaches
its duration, so a leg lasts its duration rounded up to the next step time, on both sides
alike. (Switching on the parity of ``floor((t - t_cast) / leg)`` instead aliases legs that
are not a whole number of steps into alternately long and short ones, and the flier
drifts sideways.)

Internal-counter baseline (the paper's Fig. 8): the same upwind surge of t_c, but
counter-turn legs of fixed duration ``counter_s`` instead of t_c.

Straight-upwind baseline (``Strategy.UPWIND``): after the first detection, fly upwind at
the ground speed for ever, detections or not. It is the reference every strategy is
compared with: what the wind direction alone gives, without any use of t_c.

Infotaxis (``Strategy.INFOTAXIS``, Vergassola et al. 2007): a statistical strategy beside
these, with a belief over the source's position; it has its own navigator,
``plume_pilot.infotaxis`` (``infotaxis.make_navigator`` builds either), with the same step,
outputs and counters.

Counters per flier, next to the paper's words:

* ``search_time_s``: "an accumulated time between the upwind flight portions", i.e. the
  time spent casting.
* ``search_cycles``: "number of search cycles (each cycle can contain several
  counter-turns)": casting episodes, from the end of a surge to the next detection.
* ``counter_turns``: "Each counter-turn motion lasts for t_c": cast legs.
  *Definition of both counts (resolution* ``count_resolution_s`` *= tau):* an episode or a
  leg counts 1 once it has been flown for tau; a shorter one counts the fraction of tau it
  lasted (``min(duration, tau) / tau``). So a zigzag faster than tau counts one turn per
  tau of casting, however finely the step cuts it.
  Why: after grazing a plume edge a crossing lasts one step, so t_c, and every leg of that
  cycle, is one step long; counting every leg begun counts ~1/dt legs per second of
  casting and the totals follow the step (0.05 -> 0.5 s divided them by five at
  unchanged success). With the resolution, halving dt leaves both counts unchanged:
  the sum of short legs' durations is casting time, which does not depend on dt.
  ``count_resolution_s = 0`` gives the plain counts of episodes and legs begun (which are
  also kept as ``casts_begun``/``legs_begun``). The counts are floats.
* ``detections``: onsets of detection (puff crossings begun).

Time resolution: detection is sampled at the step times. A crossing that starts at
``t_on`` (first detecting step) and ends at ``t_off`` (first non-detecting step) lasts
``t_c = t_off - t_on``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from plume_pilot.infotaxis_model import InfotaxisParams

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
    UPWIND = "upwind"
    # Vergassola et al. (2007): plume_pilot.infotaxis (its own navigator, make_navigator).
    INFOTAXIS = "infotaxis"


class CastVariant(enum.Enum):
    PAPER = "paper"
    CENTRED = "centred"
    EXPANDING = "expanding"


def _enum_field(obj: object, name: str, cls: type[enum.Enum]) -> None:
    v = getattr(obj, name)
    if isinstance(v, cls):
        return
    try:
        object.__setattr__(obj, name, cls(v))
    except ValueError:
        raise ValueError(f"{name}: must be one of {[s.value for s in cls]}, got {v!r}") from None


@dataclass(frozen=True)
class NavigatorParams:
    """Parameters of the strategy. Angles in degrees."""

    strategy: Strategy = Strategy.CROSSING_TIME
    ground_speed_m_s: float = 0.3
    alpha_min_deg: float = 30.0
    alpha_max_deg: float = 120.0
    # Leg duration for the internal-counter strategy, s.
    counter_s: float = 1.0
    # How leg durations follow from t_c (or counter_s): see the module docstring.
    cast: CastVariant = CastVariant.PAPER
    # ``expanding`` only: each leg lasts this factor times the previous one. 1.2: the best
    # worst-case gain over TI 0.05-0.30 on the training seeds 1 and 2
    # (missions/sensitivity/tune_expanding.yaml); results are reported on seed 2018.
    cast_growth: float = 1.2
    # tau of the search-cycle and counter-turn counts, s (see the module docstring).
    count_resolution_s: float = 0.25
    # Below this wind speed the upwind direction is undefined and the flier holds.
    min_wind_m_s: float = 1e-6
    # ``infotaxis`` only: the belief's grid, the decision rate and the encounter model.
    infotaxis: InfotaxisParams = field(default_factory=InfotaxisParams)

    def __post_init__(self) -> None:
        _enum_field(self, "strategy", Strategy)
        _enum_field(self, "cast", CastVariant)
        if not (math.isfinite(self.ground_speed_m_s) and self.ground_speed_m_s > 0):
            raise ValueError(f"ground_speed_m_s: must be > 0, got {self.ground_speed_m_s}")
        if not 0 <= self.alpha_min_deg <= self.alpha_max_deg <= 180:
            raise ValueError(
                "alpha_min_deg/alpha_max_deg: need 0 <= alpha_min <= alpha_max <= 180, got "
                f"{self.alpha_min_deg}, {self.alpha_max_deg}"
            )
        if not (math.isfinite(self.counter_s) and self.counter_s > 0):
            raise ValueError(f"counter_s: must be > 0, got {self.counter_s}")
        if not (math.isfinite(self.cast_growth) and self.cast_growth >= 1):
            raise ValueError(f"cast_growth: must be >= 1, got {self.cast_growth}")
        if not (math.isfinite(self.count_resolution_s) and self.count_resolution_s >= 0):
            raise ValueError(f"count_resolution_s: must be >= 0, got {self.count_resolution_s}")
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
    # Current cast leg: side (+1/-1), index within the cycle, start time and duration.
    side: np.ndarray
    leg_index: np.ndarray
    leg_start_s: np.ndarray
    leg_len_s: np.ndarray
    cast_start_s: np.ndarray
    search_cycles: np.ndarray
    counter_turns: np.ndarray
    search_time_s: np.ndarray
    detections: np.ndarray
    # Every cast and leg begun, however short (diagnostics of the counters' resolution).
    casts_begun: np.ndarray
    legs_begun: np.ndarray
    t_prev_s: float | None = None

    @classmethod
    def new(cls, seeds: np.ndarray) -> NavigatorState:
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        n = seeds.size
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        zb = np.zeros(n, dtype=bool)
        return cls(
            seeds=seeds.copy(),
            phase=np.full(n, Phase.WAIT, dtype=np.int8),
            in_puff=zb.copy(),
            t_onset_s=z.copy(),
            t_c_s=z.copy(),
            surge_end_s=z.copy(),
            alpha_rad=z.copy(),
            side=np.ones(n),
            leg_index=zi.copy(),
            leg_start_s=z.copy(),
            leg_len_s=z.copy(),
            cast_start_s=z.copy(),
            search_cycles=z.copy(),
            counter_turns=z.copy(),
            search_time_s=z.copy(),
            detections=zi.copy(),
            casts_begun=zi.copy(),
            legs_begun=zi.copy(),
        )


_SM_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_SM_M1 = np.uint64(0xBF58476D1CE4E5B9)
_SM_M2 = np.uint64(0x94D049BB133111EB)
_SM_30, _SM_27, _SM_31 = np.uint64(30), np.uint64(27), np.uint64(31)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """Counter-based hash (SplitMix64's finaliser): per-flier random numbers independent of
    the batch. Plain operators on uint64 (wrapping), so numba compiles this same function for
    the compiled twins (``experiment.kernels.stream``); callers on numpy scalars silence the
    overflow warning (:func:`_uniform`)."""
    z = x + _SM_GOLDEN
    z = (z ^ (z >> _SM_30)) * _SM_M1
    z = (z ^ (z >> _SM_27)) * _SM_M2
    return z ^ (z >> _SM_31)


def _uniform(seeds: np.ndarray, counter: np.ndarray, stream: int) -> np.ndarray:
    """Uniform [0, 1) from (seed, counter, stream)."""
    with np.errstate(over="ignore"):
        key = splitmix64(seeds ^ splitmix64(counter.astype(np.uint64) * np.uint64(4) + np.uint64(stream)))
    return (key >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def leg_duration_s(params: NavigatorParams, base_s: np.ndarray, leg_index: np.ndarray) -> np.ndarray:
    """Duration of cast leg ``leg_index`` (0 = first) of a cycle whose base duration is
    ``base_s`` (t_c, or the internal counter), under ``params.cast``."""
    base = np.asarray(base_s, dtype=float)
    k = np.asarray(leg_index)
    if params.cast is CastVariant.CENTRED:
        out = np.where(k == 0, 0.5 * base, base)
    elif params.cast is CastVariant.EXPANDING:
        out = base * params.cast_growth ** k.astype(float)
    else:
        out = base * np.ones_like(k, dtype=float)
    # A crossing lasts at least one step, so a zero base cannot occur; guard it anyway.
    return np.maximum(out, 1e-9)


def step_inputs(
    n: int, t_prev_s: float | None, t_s: float, detected: np.ndarray, wind_m_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """A navigator step's detections (n,) and wind (n, 2) as arrays, and its dt (0 on the
    first step); ValueError for the wrong number of fliers or a time that went backwards."""
    det = np.asarray(detected, dtype=bool).reshape(-1)
    wind = np.asarray(wind_m_s, dtype=float).reshape(-1, 2)
    if det.size != n or wind.shape[0] != n:
        raise ValueError(f"expected {n} fliers, got detected {det.shape}, wind {wind.shape}")
    if t_prev_s is not None and t_s < t_prev_s:
        raise ValueError(f"time went backwards: {t_s} < {t_prev_s}")
    return det, wind, 0.0 if t_prev_s is None else t_s - t_prev_s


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
        if params.strategy is Strategy.INFOTAXIS:
            raise ValueError("strategy: infotaxis is flown by plume_pilot.infotaxis.make_navigator")
        self.params = params
        self.state = NavigatorState.new(seeds)

    @property
    def n(self) -> int:
        return self.state.seeds.size

    def step(self, t_s: float, detected: np.ndarray, wind_m_s: np.ndarray) -> NavOutput:
        """Advance to time ``t_s`` with this step's detections (N,) and local wind (N, 2)."""
        st, p = self.state, self.params
        det, wind, dt = step_inputs(self.n, st.t_prev_s, t_s, detected, wind_m_s)

        # What was flown during the interval just ended: casting time, and casts and legs
        # that have now lasted the counting resolution.
        was_casting = st.phase == Phase.CAST
        st.search_time_s += np.where(was_casting, dt, 0.0)
        self._count(t_s, was_casting)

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
        started = st.phase != Phase.WAIT
        if p.strategy is Strategy.UPWIND:
            # Upwind for ever once started: never a cast.
            phase[~det & started] = Phase.SURGE
        else:
            surging = ~det & started & (left | (st.phase == Phase.SURGE))
            phase[surging] = Phase.SURGE
            # Surge over without a new detection: a search cycle begins.
            start_cast = surging & (t_s >= st.surge_end_s - _EPS_S)
            # A leg still casting switches sides once its own elapsed time reaches its duration.
            switch = (phase == Phase.CAST) & was_casting & (t_s - st.leg_start_s >= st.leg_len_s - _EPS_S)
            if start_cast.any():
                self._begin_cast(np.nonzero(start_cast)[0], t_s)
                phase[start_cast] = Phase.CAST
            if switch.any():
                self._next_leg(np.nonzero(switch)[0], t_s)
        st.phase = phase
        st.t_prev_s = t_s

        # Headings relative to the local wind: upwind is -wind; a cast leg rotates it by
        # side * alpha.
        speed = np.hypot(wind[:, 0], wind[:, 1])
        calm = speed <= p.min_wind_m_s
        up = -wind / np.where(calm, 1.0, speed)[:, None]
        ang = np.where(phase == Phase.CAST, st.side * st.alpha_rad, 0.0)
        c, s = np.cos(ang), np.sin(ang)
        head = np.stack([c * up[:, 0] - s * up[:, 1], s * up[:, 0] + c * up[:, 1]], axis=1)
        moving = (phase != Phase.WAIT) & ~calm
        vel = np.where(moving[:, None], head * p.ground_speed_m_s, 0.0)
        return NavOutput(velocity_m_s=vel, phase=phase.copy())

    def _base_s(self, idx: np.ndarray) -> np.ndarray:
        if self.params.strategy is Strategy.INTERNAL_COUNTER:
            return np.full(idx.size, self.params.counter_s)
        return self.state.t_c_s[idx]

    def _begin_cast(self, idx: np.ndarray, t_s: float) -> None:
        st, p = self.state, self.params
        cyc = st.casts_begun[idx]
        u_a = _uniform(st.seeds[idx], cyc, 0)
        u_s = _uniform(st.seeds[idx], cyc, 1)
        lo, hi = math.radians(p.alpha_min_deg), math.radians(p.alpha_max_deg)
        st.alpha_rad[idx] = lo + (hi - lo) * u_a
        st.side[idx] = np.where(u_s < 0.5, -1.0, 1.0)
        st.casts_begun[idx] += 1
        st.cast_start_s[idx] = t_s
        if p.count_resolution_s == 0:
            st.search_cycles[idx] += 1
        st.leg_index[idx] = 0
        self._start_leg(idx, t_s)

    def _next_leg(self, idx: np.ndarray, t_s: float) -> None:
        st = self.state
        st.side[idx] = -st.side[idx]
        st.leg_index[idx] += 1
        self._start_leg(idx, t_s)

    def _start_leg(self, idx: np.ndarray, t_s: float) -> None:
        st = self.state
        st.leg_start_s[idx] = t_s
        st.leg_len_s[idx] = leg_duration_s(self.params, self._base_s(idx), st.leg_index[idx])
        st.legs_begun[idx] += 1
        if self.params.count_resolution_s == 0:
            st.counter_turns[idx] += 1

    def _count(self, t_s: float, was_casting: np.ndarray) -> None:
        """Credit the interval just flown to the cast and the leg in progress: each counts
        ``min(flown, resolution) / resolution``, so it reaches 1 once flown for the resolution."""
        st, res = self.state, self.params.count_resolution_s
        if res == 0:
            return
        t_prev = t_s if st.t_prev_s is None else st.t_prev_s
        for start, total in ((st.cast_start_s, st.search_cycles), (st.leg_start_s, st.counter_turns)):
            gain = np.minimum(t_s - start, res) - np.minimum(t_prev - start, res)
            total += np.where(was_casting, np.maximum(gain, 0.0) / res, 0.0)

    def counters(self) -> dict[str, np.ndarray]:
        st = self.state
        return {
            "search_cycles": st.search_cycles.copy(),
            "counter_turns": st.counter_turns.copy(),
            "search_time_s": st.search_time_s.copy(),
            "detections": st.detections.copy(),
            "t_c_s": st.t_c_s.copy(),
            "casts_begun": st.casts_begun.copy(),
            "legs_begun": st.legs_begun.copy(),
        }


def flier_seeds(rng: np.random.Generator, n: int) -> np.ndarray:
    """Per-flier seeds drawn from an injected generator."""
    return rng.integers(0, 2**63, size=n, dtype=np.uint64)
