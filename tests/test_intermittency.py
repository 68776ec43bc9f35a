"""sim.intermittency on a synthetic field whose on-axis odour is a known square wave."""

from __future__ import annotations

import numpy as np
import pytest

from plume_common.errors import ParameterError
from sim.intermittency import episode_lengths, measure_axis_intermittency


class SquareWave:
    """Odour 1 at x < 10 m during the first ``on`` of every ``period`` steps, else 0;
    never any beyond 10 m."""

    n_fields = 2

    def __init__(self, on: int, period: int) -> None:
        self.on, self.period, self.k = on, period, 0

    def step(self, dt_s: float) -> None:
        self.k += 1

    def concentration(self, xy: np.ndarray, z_m: float = 0.0) -> np.ndarray:
        live = (self.k % self.period) < self.on
        return np.where(xy[..., 0] < 10.0, float(live), 0.0)


def test_episode_lengths_leave_out_runs_cut_by_the_window() -> None:
    a = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 0, 1, 1], dtype=bool)
    assert episode_lengths(a).tolist() == [3, 1]


def test_share_and_episode_length_of_a_known_square_wave() -> None:
    dt = 0.05
    r = measure_axis_intermittency(
        SquareWave(on=3, period=10),
        threshold=0.5,
        x_m=np.array([5.0, 15.0]),
        duration_s=100 * dt,
        dt_s=dt,
        spin_up_s=0.0,
    )
    assert r.detected_share[0] == pytest.approx(0.3)
    assert r.median_episode_s[0] == pytest.approx(3 * dt)
    assert r.n_episodes[0] == 2 * 9  # both fields; the first episode is cut by the window start
    assert r.detected_share[1] == 0.0 and np.isnan(r.median_episode_s[1]) and r.n_episodes[1] == 0
    assert r.summary()["median_episode_s"][1] is None


def test_bad_arguments_name_the_parameter() -> None:
    with pytest.raises(ParameterError, match="dt_s"):
        measure_axis_intermittency(
            SquareWave(1, 2), threshold=0.5, x_m=np.array([1.0]), duration_s=1.0, dt_s=0.0, spin_up_s=0.0
        )
