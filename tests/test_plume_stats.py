"""``plume-pilot experiment --plume-stats``: each group's world measured, nothing flown."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import plume_pilot.experiment.plume_stats as plume_stats
import plume_pilot.experiment.start as start
from plume_pilot.cli import main
from plume_pilot.experiment import load_spec


@pytest.fixture
def short_measurement(monkeypatch: pytest.MonkeyPatch):
    """A 20 s average on one field, so the test takes seconds; the cache is cleared around
    it so no other test sees these widths."""
    for mod in (start, plume_stats):
        monkeypatch.setattr(mod, "MEASURE_S", 20.0)
        monkeypatch.setattr(mod, "MEASURE_FIELDS", 1)
        monkeypatch.setattr(mod, "SPIN_UP_MARGIN_S", 0.0)
    start.measure_start_plume.cache_clear()
    yield
    start.measure_start_plume.cache_clear()


def test_plume_stats_measures_every_group_and_flies_nothing(tmp_path: Path, short_measurement) -> None:
    f = tmp_path / "ps.yaml"
    f.write_text(
        "name: ps\nsweep:\n  wind.turbulence_intensity: [0.05, 0.30]\n  navigator.cast: [paper, centred]\n"
        "fixed:\n  dt_s: 0.25\nn_fields: 1\nfliers_per_field: 2\nstart: {x_min_m: 6.0, x_max_m: 8.0}\n"
    )
    out = tmp_path / "out"
    assert main(["experiment", str(f), "--plume-stats", "--out", str(out)]) == 0
    assert not (out / "flights.csv").exists()
    doc = json.loads((out / "plume_stats.json").read_text())
    assert [g["group"] for g in doc["groups"]] == [0, 1, 2, 3]
    spec, groups = load_spec(f)
    for row, g in zip(doc["groups"], groups, strict=True):
        # The widths are those the experiment draws its starts within (same measurement).
        vp = start.measure_start_plume(g.world, float(g.detector.threshold), spec.seed, 6.0, 8.0)
        assert row["virtual_plume"]["half_width_m"] == vp.half_width_m.tolist()
        assert all(0.0 <= s <= 1.0 for s in row["axis"]["detected_share"])
        assert row["axis"]["x_m"] == [2.0, 5.0, 10.0, 20.0]
    # Groups that differ only in the cast share a world, hence their statistics.
    by_ti: dict[float, list[dict]] = {}
    for row, g in zip(doc["groups"], groups, strict=True):
        by_ti.setdefault(g.params["wind.turbulence_intensity"], []).append(row)
    for rows in by_ti.values():
        assert rows[0]["axis"] == rows[1]["axis"]
    assert by_ti[0.05][0]["axis"] != by_ti[0.30][0]["axis"]
    with open(out / "plume_stats.csv") as fh:
        assert len(list(csv.reader(fh))) == 1 + 4
    assert "detected on axis at 10 m" in (out / "plume_stats.md").read_text()
