"""How often, and for how long, a fixed sensor on the plume's axis reads odour.

The paper's plume is "patchy ... alternated with gaps of clean air", and its fliers time the
puffs they cross (t_c). This is the stationary view of the same thing: at stations on the
mean-wind axis (y = 0), the share of time the concentration is at or above the detector's
threshold C*, and how long each episode above it lasts. A flier crossing the same puffs while
flying upwind at ground speed v sees episodes shorter by about U / (U + v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plume_common.errors import ParameterError
from sim.stats import PlumeField


@dataclass(frozen=True)
class AxisIntermittency:
    """Per station ``x_m``: ``detected_share`` of the samples at or above the threshold, and
    the median / count of whole episodes above it (episodes cut by the window's ends are
    left out, so a station detected throughout has no episode and a NaN median)."""

    x_m: np.ndarray
    detected_share: np.ndarray
    median_episode_s: np.ndarray
    n_episodes: np.ndarray
    averaged_s: float

    def summary(self) -> dict:
        return {
            "x_m": self.x_m.tolist(),
            "detected_share": self.detected_share.tolist(),
            "median_episode_s": [None if np.isnan(v) else float(v) for v in self.median_episode_s],
            "n_episodes": self.n_episodes.tolist(),
            "averaged_s": self.averaged_s,
        }


def episode_lengths(above: np.ndarray) -> np.ndarray:
    """Lengths (in samples) of the runs of True in ``above`` (1-D) that start and end inside it."""
    a = np.concatenate([[False], np.asarray(above, dtype=bool), [False]])
    d = np.diff(a.astype(np.int8))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    whole = (starts > 0) & (ends < above.size)
    return (ends - starts)[whole]


def measure_axis_intermittency(
    field: PlumeField,
    *,
    threshold: float,
    x_m: np.ndarray,
    duration_s: float,
    dt_s: float,
    spin_up_s: float,
    z_m: float = 0.0,
) -> AxisIntermittency:
    """Step ``field`` for ``spin_up_s``, then read (x, 0) every step for ``duration_s``; the
    share and episodes are pooled over the field's realisations. The field is stepped in place."""
    for name, v in (("threshold", threshold), ("duration_s", duration_s), ("dt_s", dt_s)):
        if not (np.isfinite(v) and v > 0):
            raise ParameterError(name, f"must be > 0, got {v}")
    if not (np.isfinite(spin_up_s) and spin_up_s >= 0):
        raise ParameterError("spin_up_s", f"must be >= 0, got {spin_up_s}")
    xs = np.asarray(x_m, dtype=float)
    if xs.ndim != 1 or xs.size == 0:
        raise ParameterError("x_m", "need at least one station")
    pts = np.zeros((field.n_fields, xs.size, 2))
    pts[:, :, 0] = xs
    for _ in range(int(round(spin_up_s / dt_s))):
        field.step(dt_s)
    n_steps = int(round(duration_s / dt_s))
    above = np.zeros((n_steps, field.n_fields, xs.size), dtype=bool)
    for k in range(n_steps):
        above[k] = field.concentration(pts, z_m) >= threshold
        field.step(dt_s)
    share = above.mean(axis=(0, 1))
    med = np.full(xs.size, np.nan)
    counts = np.zeros(xs.size, dtype=np.int64)
    for j in range(xs.size):
        runs = np.concatenate([episode_lengths(above[:, f, j]) for f in range(field.n_fields)])
        counts[j] = runs.size
        if runs.size:
            med[j] = float(np.median(runs)) * dt_s
    return AxisIntermittency(
        x_m=xs, detected_share=share, median_episode_s=med, n_episodes=counts, averaged_s=n_steps * dt_s
    )
