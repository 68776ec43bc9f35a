"""The strategies' side-by-side table: Wilson intervals, paired gains, the twins' check."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from plume_pilot.infotaxis_compare import compare, main, write

_HEAD = ["group", "field", "flier", "baseline", "started", "crossed", "crossing_y_m", "flight_time_s"]
_HEAD += ["trajectory_length_m", "wind.turbulence_intensity", "success_r0.15m"]


def _out(tmp: Path, name: str, mine: list[bool], twins: list[bool]) -> Path:
    d = tmp / name
    d.mkdir()
    with open(d / "flights.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_HEAD)
        for base, hits in ((False, mine), (True, twins)):
            for i, s in enumerate(hits):
                w.writerow([0, 0, i, base, True, True, 0.1 if s else 1.0, 10.0 + i, 3.0, 0.15, s])
    return d


def test_success_twins_and_gain(tmp_path: Path) -> None:
    twins = [True, False, False, False]
    a = _out(tmp_path, "a", [True, True, True, False], twins)
    b = _out(tmp_path, "b", [False, False, False, False], twins)
    records, same = compare({"a": a, "b": b})
    assert same
    ra, rb = records
    assert ra["success"] == 0.75 and ra["baseline"] == 0.25 and ra["gain"] == 0.5
    assert ra["wilson"][0] < 0.75 < ra["wilson"][1]
    assert rb["gain"] == -0.25 and ra["time_s"] == pytest.approx(11.0)
    write(records, same, tmp_path / "out")
    assert "| a | 0.15 | 0.15m | 4 | 0.750" in (tmp_path / "out" / "strategies.md").read_text()
    assert (tmp_path / "out" / "strategies.png").stat().st_size > 0


def test_different_twins_are_flagged(tmp_path: Path) -> None:
    a = _out(tmp_path, "a", [True, False], [True, False])
    b = _out(tmp_path, "b", [True, False], [False, True])
    assert not compare({"a": a, "b": b})[1]


def test_bad_arguments_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert main([f"a={tmp_path}", str(tmp_path / "o")]) == 2
    assert "no flights.csv" in capsys.readouterr().err


def _summary(d: Path, sweep: dict, fixed: dict) -> None:
    import json

    exp = {"sweep": sweep, "fixed": fixed, "n_fields": 1, "fliers_per_field": 4, "seed": 2018}
    (d / "summary.json").write_text(
        json.dumps({"experiment": d.name, "seed": 2018, "config": {"experiment": exp}})
    )


def test_strategies_on_the_same_worlds_get_a_section_and_a_paired_difference(tmp_path: Path) -> None:
    from plume_pilot.report.strategies import section

    twins = [True, False, False, False]
    a = _out(tmp_path, "a", [True, True, True, False], twins)
    b = _out(tmp_path, "b", [True, False, False, False], twins)
    c = _out(tmp_path, "c", [False, False, False, False], twins)
    ti = {"wind.turbulence_intensity": [0.15]}
    _summary(a, ti, {})
    _summary(b, ti, {"navigator.strategy": "infotaxis"})
    _summary(c, {"wind.meandering": [0.1]}, {})  # another sweep: not the same worlds
    lines, pngs = section({"a": a, "b": b, "c": c}, tmp_path)
    text = "\n".join(lines)
    assert "## Strategies on the same worlds" in text and "`a`, `b`" in text and "`c`" not in text
    # b's best other is a, on the same four fliers: 1/4 - 3/4.
    assert "| b | 0.15 | 0.15m | 4 | 0.250" in text and "a: -0.500" in text
    assert pngs == ["strategies.png"] and (tmp_path / "strategies.png").stat().st_size > 0
    assert section({"a": a, "c": c}, tmp_path) == ([], [])


@pytest.mark.parametrize("sub", ["strategies", "strategies/far"])
def test_the_strategies_files_fly_the_same_worlds(sub: str) -> None:
    """Every file of a comparison has the same groups, fields, starts, batching and seed,
    and they differ in the strategy only."""
    from plume_pilot.experiment import load_spec

    files = sorted((Path(__file__).resolve().parents[1] / "missions" / sub).glob("*.yaml"))
    assert [f.stem for f in files] == ["centred", "expanding", "infotaxis", "paper"]
    specs = [load_spec(f)[0] for f in files]
    keys = ("sweep", "n_fields", "fliers_per_field", "fields_per_batch", "start", "time_limit_s", "seed")
    assert len({tuple(repr(getattr(s, k)) for k in keys) for s in specs}) == 1
    assert len({repr(s.fixed) for s in specs}) == 4
