"""The SITL's ground truth agrees with the project's flight metrics (same definitions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plume_pilot.metrics import crossing
from sim.sitl.truth import Truth


@pytest.mark.parametrize("seed", range(20))
def test_truth_crossing_matches_metrics_crossing(seed):
    rng = np.random.default_rng(seed)
    n = 400
    t = np.arange(n) * 0.05
    # A wandering path that starts downwind (x > 0) and may or may not cross x = 0.
    xy = np.cumsum(rng.normal([-0.02, 0.0], 0.1, (n, 2)), axis=0) + [rng.uniform(0.5, 3.0), 0.0]
    tr = Truth([0.5, 1.0], source_height_m=2.0)
    for k in range(n):
        tr.update(t[k], 0.05, xy[k, 0], xy[k, 1], 2.0, xy[k, 0], xy[k, 1], in_air=True)
    i, t_x, y_x = crossing(t, xy)
    f = tr.final(t[-1])
    assert f["crossed_source_line"] == (i is not None)
    if i is not None:
        assert f["crossing_t_s"] == pytest.approx(t_x) and f["crossing_plume_y_m"] == pytest.approx(y_x)
        assert f["success"] == {"0.5": abs(y_x) <= 0.5, "1": abs(y_x) <= 1.0}
    else:
        assert f["crossing_plume_y_m"] is None and not any(f["success"].values())
    assert f["closest_approach_m"] == pytest.approx(float(np.hypot(xy[:, 0], xy[:, 1]).min()))
    seg = np.diff(xy, axis=0)
    assert f["distance_travelled_m"] == pytest.approx(float(np.hypot(seg[:, 0], seg[:, 1]).sum()))


def test_truth_ignores_ground_time_and_crossings_on_the_ground():
    tr = Truth([1.0], source_height_m=0.0)
    tr.update(0.0, 0.1, 0.0, 0.0, 0.0, 1.0, 0.0, in_air=False)
    tr.update(0.1, 0.1, 0.0, 0.0, 0.0, -1.0, 0.0, in_air=False)  # "crossed" while landed
    f = tr.final(0.1)
    assert not f["crossed_source_line"] and f["closest_approach_m"] is None and f["time_of_flight_s"] == 0.0
    tr.update(0.2, 0.1, 0.0, 0.0, 1.0, 2.0, 0.5, in_air=True)
    tr.update(0.3, 0.1, 0.0, 0.0, 1.0, -2.0, 0.5, in_air=True)
    f = tr.final(0.3)
    assert f["crossed_source_line"] and f["crossing_plume_y_m"] == pytest.approx(0.5)
    assert f["time_of_flight_s"] == pytest.approx(0.05)  # lift-off at 0.2, crossing at 0.25
    assert f["closest_approach_3d_m"] == pytest.approx(math.hypot(2.0, 0.5, 1.0))
