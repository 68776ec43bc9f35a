"""report.py: statistics from flights, Table 1 layout, and the verdicts on the paper's claims,
checked on synthetic data where the right answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plume_pilot import report


def _flights(spec: dict[tuple[int, int], list[tuple[bool, bool]]]) -> dict[str, np.ndarray]:
    """{(group, field): [(started, success), ...]} -> flights columns."""
    cols: dict[str, list] = {
        k: []
        for k in (
            "group",
            "field",
            "started",
            "crossed",
            "success_r0.25m",
            "y0_m",
            *[m for m, _ in report.METRICS],
        )
    }
    for (g, f), fl in spec.items():
        for i, (st, ok) in enumerate(fl):
            cols["group"].append(g)
            cols["field"].append(f)
            cols["started"].append(st)
            cols["crossed"].append(ok)
            cols["success_r0.25m"].append(ok)
            cols["y0_m"].append(0.1 * i * (-1) ** i)
            for m, _ in report.METRICS:
                cols[m].append(float(i) if st else np.nan)
    return {k: np.array(v) for k, v in cols.items()}


def test_summary_counts_rates_and_sd_over_fields() -> None:
    fl = _flights(
        {
            (0, 0): [(True, True), (True, False), (False, False), (True, True)],  # 2/3
            (0, 1): [(True, False), (True, False), (False, False), (False, False)],  # 0/2
        }
    )
    groups = [{"group": 0, "params": {"wind.turbulence_intensity": 0.15}, "reference": False}]
    (e,) = report.summarise(fl, groups, [0.25])
    assert e["n_fliers"] == 8 and e["n_flights"] == 5 and e["n_never_started"] == 3
    assert e["success_rate"] == pytest.approx(2 / 5)
    assert e["success_field_rates"] == pytest.approx([2 / 3, 0.0])
    assert e["success_sd"] == pytest.approx(np.std([2 / 3, 0.0], ddof=1))
    # Metrics over the successful flights only (flier indices 0 and 3 of field 0).
    assert e["metrics"]["flight_time_s"]["mean"] == pytest.approx(1.5)
    assert e["metrics"]["flight_time_s"]["n"] == 2
    assert e["ti"] == 0.15
    # No baseline rows: no baseline figures.
    assert e["baseline_success_rate"] is None and e["gain_ci95"] is None


def test_summary_pairs_each_flight_with_its_flown_baseline_twin() -> None:
    strat = {
        (0, 0): [(True, True), (True, False), (False, False), (True, True)],
        (0, 1): [(True, False), (True, True), (False, False), (False, False)],
    }
    base = {
        (0, 0): [(True, False), (True, False), (False, False), (True, True)],
        (0, 1): [(True, False), (True, False), (False, False), (False, False)],
    }
    a, b = _flights(strat), _flights(base)
    fl = {k: np.concatenate([a[k], b[k]]) for k in a}
    fl["baseline"] = np.array([False] * 8 + [True] * 8)
    fl["flier"] = np.array([0, 1, 2, 3] * 4)
    groups = [{"group": 0, "params": {"wind.turbulence_intensity": 0.15}, "reference": False}]
    (e,) = report.summarise(fl, groups, [0.25])
    assert e["n_fliers"] == 8 and e["n_flights"] == 5
    assert e["success_rate"] == pytest.approx(3 / 5)
    assert e["baseline_success_rate"] == pytest.approx(1 / 5)
    assert e["gain_over_baseline"] == pytest.approx(2 / 5)
    lo, hi = e["gain_ci95"]
    # Two fields: resampling gives field 0 alone (1/3), field 1 alone (1/2) or both (2/5).
    assert lo == pytest.approx(1 / 3) and hi == pytest.approx(1 / 2)


def _summary(
    key: str,
    points: list[tuple[float | None, float, float]],
    radii: tuple = (0.25,),
    metrics: dict | None = None,
) -> dict:
    """A summary with one entry per (value, success, sd); value None = reference group."""
    groups = []
    for i, (v, s, sd) in enumerate(points):
        for r in radii:
            groups.append(
                {
                    "group": i,
                    "params": {key: v} if v is not None else {"navigator.strategy": "crossing_time"},
                    "reference": v is None,
                    "radius_m": r,
                    "success_rate": s,
                    "success_sd": sd,
                    "n_fields": 10,
                    "n_fliers": 1000,
                    "n_flights": 900,
                    "n_never_started": 100,
                    "metrics": (metrics or {}).get(
                        v, {m: {"mean": 1.0, "sd": 0.1, "n": 5} for m, _ in report.METRICS}
                    ),
                }
            )
    return {
        "experiment": key,
        "seed": 1,
        "groups": groups,
        "config": {
            "experiment": {
                "sweep": {key: [p[0] for p in points if p[0] is not None]},
                "radii_m": list(radii),
            },
            "groups": [],
        },
    }


def _verdict(summaries: dict, claim_start: str) -> str:
    return next(v for c, _, v in report.conclusions(summaries) if c.startswith(claim_start))


def test_success_decrease_verdict_follows_the_data() -> None:
    down = _summary(
        report.TI_KEY, [(0.05, 0.9, 0.03), (0.15, 0.8, 0.03), (0.3, 0.7, 0.03)], radii=(0.15, 0.25)
    )
    assert _verdict({"t": down}, "Success decreases") == "holds"
    assert _verdict({"t": down}, "Success is about 80") == "holds"
    flat = _summary(report.TI_KEY, [(0.05, 0.30, 0.05), (0.15, 0.31, 0.05), (0.3, 0.29, 0.05)])
    assert _verdict({"t": flat}, "Success decreases") == "does not hold"
    assert _verdict({"t": flat}, "Success is about 80") == "does not hold"


def test_counter_turn_verdict() -> None:
    def m(ct: float, sc: float) -> dict:
        d = {k: {"mean": 1.0, "sd": 0.1, "n": 5} for k, _ in report.METRICS}
        d["counter_turns"] = {"mean": ct, "sd": 1.0, "n": 5}
        d["search_cycles"] = {"mean": sc, "sd": 1.0, "n": 5}
        return d

    pts = [(0.05, 0.8, 0.03), (0.15, 0.8, 0.03), (0.3, 0.8, 0.03)]
    falling = _summary(report.TI_KEY, pts, metrics={0.05: m(30, 26), 0.15: m(18, 25), 0.3: m(13, 17)})
    assert _verdict({"t": falling}, "Counter-turns") == "holds"
    mixed = _summary(report.TI_KEY, pts, metrics={0.05: m(30, 20), 0.15: m(18, 25), 0.3: m(13, 27)})
    assert _verdict({"t": mixed}, "Counter-turns") == "partly holds"


def test_meandering_gusts_and_counter_verdicts() -> None:
    me = _summary(report.MEANDER_KEY, [(0.0, 0.8, 0.03), (0.1, 0.6, 0.03), (0.2, 0.4, 0.03)])
    gu = _summary(report.GUST_KEY, [(0.0, 0.8, 0.03), (0.25, 0.78, 0.03), (0.5, 0.79, 0.03)])
    s = {"m": me, "g": gu}
    assert _verdict(s, "Meandering lowers") == "holds"
    assert _verdict(s, "Gusts barely") == "holds"
    gu_bad = _summary(report.GUST_KEY, [(0.0, 0.8, 0.03), (0.25, 0.6, 0.03), (0.5, 0.4, 0.03)])
    assert _verdict({"g": gu_bad}, "Gusts barely") == "does not hold"
    me_flat = _summary(report.MEANDER_KEY, [(0.0, 0.8, 0.03), (0.2, 0.79, 0.03)])
    assert _verdict({"m": me_flat}, "Meandering lowers") == "does not hold"
    ic = _summary(
        report.COUNTER_KEY, [(0.5, 0.5, 0.03), (1.0, 0.7, 0.03), (4.0, 0.2, 0.03), (None, 0.75, 0.03)]
    )
    assert _verdict({"c": ic}, "The internal counter") == "holds"
    ic_better = _summary(report.COUNTER_KEY, [(0.5, 0.9, 0.03), (4.0, 0.2, 0.03), (None, 0.5, 0.03)])
    assert _verdict({"c": ic_better}, "The internal counter") == "partly holds"


def test_table1_layout_and_reproduction_md(tmp_path) -> None:
    s = _summary(report.TI_KEY, [(0.05, 0.9, 0.03), (0.1, 0.85, 0.03), (0.15, 0.8, 0.03), (0.3, 0.7, 0.03)])
    cols = report.write_table1(tmp_path, s)
    assert [c for c, _ in cols] == ["0.05", "0.15", "0.3"]  # the paper's three columns
    md = (tmp_path / "table1.md").read_text()
    assert "Trajectory length (m)" in md and "# counter-turns" in md
    rep = report.reproduction_md({"ti": s}, ["fig5_success_vs_ti.png"])
    assert "73.37 (25.62)" in rep  # paper's flight time at TI 0.05 beside ours
    assert "| 0.1 | 0.850 ± 0.030 |" in rep
    assert "Not tested here" in rep  # meandering/gusts/counter need the other files


def test_read_flights_types(tmp_path) -> None:
    p = tmp_path / "f.csv"
    p.write_text(
        "group,started,crossing_y_m,experiment,field_seed\n0,True,nan,a,18446744073709551615\n"
        "1,False,0.5,a,3\n"
    )
    c = report.read_flights(p)
    assert c["group"].dtype == np.int64 and c["started"].dtype == bool
    assert np.isnan(c["crossing_y_m"][0]) and c["experiment"][1] == "a"
    assert int(c["field_seed"][0]) == 2**64 - 1


def test_non_monotonic_meandering_only_partly_holds() -> None:
    me = _summary(report.MEANDER_KEY, [(0.0, 0.5, 0.03), (0.1, 0.7, 0.03), (0.2, 0.3, 0.03)])
    assert _verdict({"m": me}, "Meandering lowers") == "partly holds"


def test_strategy_vs_straight_upwind_baseline() -> None:
    s = _summary(report.TI_KEY, [(0.05, 0.8, 0.03), (0.3, 0.7, 0.03)])
    for e, b, ci in zip(s["groups"], (0.5, 0.69), ([0.2, 0.4], [-0.05, 0.07]), strict=True):
        e["baseline_success_rate"] = b
        e["gain_over_baseline"] = e["success_rate"] - b
        e["gain_ci95"] = ci
    assert _verdict({"t": s}, "(Implied) The strategy beats") == "partly holds"
    for e in s["groups"]:
        e["gain_ci95"] = [0.1, 0.5]
    assert _verdict({"t": s}, "(Implied) The strategy beats") == "holds"


def test_claims_are_a_registry_one_function_per_claim() -> None:
    texts = [c.text for c in report.CLAIMS]
    assert len(set(texts)) == len(texts)
    # Nothing to test against: every claim says so (None), and the stated ones are listed.
    assert all(c.measure({}) is None for c in report.CLAIMS)
    assert report.conclusions({}) == []
    assert report.untested({}) == [c.text for c in report.CLAIMS if c.mention_untested]
    # A TI sweep tests exactly the TI claims, each verdict under its own claim's text.
    s = _summary(report.TI_KEY, [(0.05, 0.9, 0.03), (0.15, 0.8, 0.03), (0.3, 0.7, 0.03)])
    got = [v[0] for v in report.conclusions({"ti": s})]
    assert got == [c.text for c in report.CLAIMS if c.measure({"ti": s}) is not None]
    assert "Meandering lowers success." not in got and got[0].startswith("Success is about 80 %")


_NO_BACKEND = """
import sys, tempfile
from pathlib import Path
import matplotlib
before = dict.__getitem__(matplotlib.rcParams, "backend")
import plume_pilot.report as r
s = json_summary = __import__("json").loads(sys.argv[1])
out = Path(tempfile.mkdtemp())
name = r.fig_success(out, s, r.TI_KEY)
assert (out / f"{name}.png").read_bytes()[:4] == b"\\x89PNG"
assert dict.__getitem__(matplotlib.rcParams, "backend") == before, "report selected a backend"
assert "matplotlib.pyplot" not in sys.modules, "report imported pyplot"
assert not [m for m in sys.modules if m.startswith("plume_pilot.experiment")], "report imported the runner"
print("ok")
"""


def test_report_draws_without_pyplot_a_backend_or_the_runner() -> None:
    import json
    import subprocess
    import sys

    s = _summary(report.TI_KEY, [(0.05, 0.9, 0.03), (0.3, 0.7, 0.03)])
    r = subprocess.run(
        [sys.executable, "-c", _NO_BACKEND, json.dumps(s)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_every_group_table_sets_each_group_beside_its_baseline() -> None:
    """A two-key sensitivity sweep: one row per group, its swept values, each radius's
    success / baseline / gain [interval], and the start region it used."""
    s = _summary("plume.release_period_s", [(0.5, 0.40, 0.03), (1.0, 0.30, 0.03)], radii=(0.15, 0.25))
    s["config"]["experiment"]["sweep"] = {
        "plume.release_period_s": [0.5, 1.0],
        report.TI_KEY: [0.15],
    }
    for e in s["groups"]:
        e["params"][report.TI_KEY] = 0.15
        e.update(baseline_success_rate=0.25, gain_over_baseline=e["success_rate"] - 0.25)
        e["gain_ci95"] = [e["gain_over_baseline"] - 0.02, e["gain_over_baseline"] + 0.02]
    s["virtual_plumes"] = {"0": {"half_width_m": [0.1, 0.2, 0.3, 0.4, 0.5]}}
    s["config"]["experiment"]["start"] = {"x_min_m": 6.0, "x_max_m": 20.0}
    rep = report.reproduction_md({"rp": s}, [])
    assert "## Every group of `rp`" in rep
    assert "| release_period_s | turbulence_intensity | R = 0.15 m | R = 0.25 m |" in rep
    row0 = next(line for line in rep.splitlines() if line.startswith("| 0.5 | 0.15 |"))
    assert "0.400 / 0.250 / +0.150 [+0.130, +0.170]" in row0
    assert "| 0.10 / 0.30 / 0.50 |" in row0  # first / middle / last station
    row1 = next(line for line in rep.splitlines() if line.startswith("| 1.0 | 0.15 |"))
    assert "0.300 / 0.250 / +0.050 [+0.030, +0.070]" in row1 and "| - |" in row1


def test_wilson_interval_known_values():
    from plume_pilot.report.tables import wilson_interval

    assert wilson_interval(0, 0) is None
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and math.isclose(hi, 0.2775, abs_tol=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert math.isclose(lo, 0.7225, abs_tol=1e-4) and hi == 1.0
    lo, hi = wilson_interval(5, 10)
    assert math.isclose(lo, 0.2366, abs_tol=1e-4) and math.isclose(hi, 0.7634, abs_tol=1e-4)


def test_a_figure_is_laid_out_and_drawn_once(tmp_path, monkeypatch) -> None:
    """``Figure.tight_layout`` leaves a placeholder layout engine on the figure, for which
    ``savefig`` lays the whole figure out again before drawing it; the report's figures are
    drawn once each, with the tight layout applied."""
    from matplotlib.figure import Figure

    draws = []
    orig = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, r: (draws.append(type(r).__name__), orig(self, r))[1])
    s = _summary(report.TI_KEY, [(0.05, 0.9, 0.03), (0.3, 0.7, 0.03)])
    name = report.fig_success(tmp_path, s, report.TI_KEY)
    assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    # One draw of the PNG; the layout's own measuring pass does not call Figure.draw.
    assert draws == ["RendererAgg"]
