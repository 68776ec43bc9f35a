"""`plume-pilot bench` smoke test at a tiny size: it runs, agrees with the brute force, and
prints every section. Nothing about wall time is asserted."""

from __future__ import annotations

from pathlib import Path

import pytest

from plume_pilot import bench, cli

TINY = """\
name: tiny
sweep:
  wind.turbulence_intensity: [0.3]
n_fields: 2
fliers_per_field: 3
time_limit_s: 5.0
# Fixed starts: no virtual plume to measure (the numpy reference's dense measurement is slow).
start: {y_half_width_m: 0.3}
"""


def test_bench_runner_agrees_with_brute_force() -> None:
    res = bench.bench_runner(n_fields=2, n_fliers=3, steps=3, brute_steps=2, warm_s=8.0)
    assert res["same positions after brute-force steps"] is True
    assert res["vectorised flier-steps/s (median of steps)"] > 0
    assert res["brute-force flier-steps/s (median of steps)"] > 0


def test_bench_cli_smoke(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "tiny.yaml").write_text(TINY)
    rc = cli.main(
        [
            "bench",
            "--fields",
            "2",
            "--fliers",
            "3",
            "--steps",
            "2",
            "--brute-steps",
            "1",
            "--paper-dir",
            str(tmp_path),
            "--workers",
            "1",
            "--out",
            str(tmp_path / "o"),
            "--no-hooks",
            "--sweep-repeats",
            "2",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    for label in (
        "median sweep wall time (s)",
        "wall time of each run (s)",
        "vectorised flier-steps/s (median of steps)",
        "brute-force flier-steps/s (median of steps)",
        "speed-up",
        "sweep wall time (s)",
        "peak RSS",
        "same positions after brute-force steps     True",
    ):
        assert label in out
    assert "flights                                    6\n" in out
    assert (tmp_path / "o" / "tiny" / "summary.json").exists()


def test_bench_both_kernels_agree_and_curves_are_written(tmp_path: Path) -> None:
    from plume_pilot.bench.curves import cost_curves

    res = bench.bench_runner(n_fields=2, n_fliers=3, steps=3, brute_steps=1, warm_s=8.0)
    assert res["same positions, compiled vs numpy, all steps"] is True
    rows = cost_curves(fliers=(10,), release_periods_s=(2.0,), budget_s=0.0, out_dir=tmp_path, repeats=2)
    assert {(r["curve"], r["backend"]) for r in rows} == {
        (c, b) for c in ("fliers", "puffs") for b in ("compiled", "numpy")
    }
    assert all(r["flier_steps_per_s"] > 0 and r["peak_rss_mb"] > 0 for r in rows)
    # Two runs a point: the median of two lies between them.
    assert all(r["rounds"] == 2 for r in rows)
    assert all(
        r["flier_steps_per_s_min"] <= r["flier_steps_per_s"] <= r["flier_steps_per_s_max"] for r in rows
    )
    assert (tmp_path / "cost_curves.png").stat().st_size > 0
    assert len((tmp_path / "cost_curves.csv").read_text().splitlines()) == 1 + len(rows)


def test_bench_dask_one_and_two_workers_same_bytes() -> None:
    pytest.importorskip("distributed")
    from plume_pilot.bench.dask import bench_dask

    res = bench_dask(n_flights=40, time_limit_s=4.0, repeats=2)
    assert res["flights"] == 40 and res["batches"] == 20
    assert len(res["speed-up of each pair"].split(", ")) == 2
    assert res["same flights.csv bytes"] is True


def test_bench_empty_paper_dir_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = cli.main(
        [
            "bench",
            "--fields",
            "1",
            "--fliers",
            "1",
            "--steps",
            "1",
            "--brute-steps",
            "1",
            "--paper-dir",
            str(tmp_path),
            "--no-hooks",
        ]
    )
    assert rc == 2
    assert "no experiment files" in capsys.readouterr().err


def test_readme_cluster_settings_are_the_bench_dask_settings() -> None:
    """The README's distributed.yaml for a cluster sets what the bench's local cluster runs with."""
    pytest.importorskip("distributed")
    import dask
    import yaml

    from plume_pilot.bench.dask import QUIET_DASK

    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("QUIET_DASK", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    with dask.config.set(yaml.safe_load(block)):
        assert {k: dask.config.get(k) for k in QUIET_DASK} == QUIET_DASK


def test_bench_campaign_dask_one_and_two_workers_same_flights(tmp_path: Path) -> None:
    """The campaign bench flies on a local cluster of 1 and 2 workers; same flights.csv."""
    pytest.importorskip("distributed")
    from plume_pilot.bench.dask import bench_campaign_dask

    root = Path(__file__).parents[1]
    f = tmp_path / "c.yaml"
    f.write_text(
        f"name: b\nmission: {root / 'missions/demo.yaml'}\nscenario: {root / 'missions/sitl/demo.yaml'}\n"
        "grid: {autopilot: [px4, ardupilot]}\nflights: 2\nseed: 5\nmax_mission_time_s: 20\nideal: false\n"
    )
    res = bench_campaign_dask(str(f), n_flights=2, repeats=1)
    assert res["same flights.csv but wall_s"] is True
    assert res["wall time, 2 Dask worker(s), median (s)"] > 0
    assert res["cores busy on average, 1 worker(s) and their flights"] > 0


def test_bench_infotaxis_step_times_every_step(capsys: pytest.CaptureFixture) -> None:
    from plume_pilot.bench.infotaxis_step import bench_infotaxis_step

    r = bench_infotaxis_step(1)
    # Every search step was timed, and each contains one navigator step.
    assert r["steps timed"] > 100
    assert 0 < r["navigator step median (ms)"] <= r["search step median (ms)"]
    assert r["navigator step p99 (ms)"] <= r["navigator step max (ms)"]
    assert r["step budget (ms)"] == 100.0
    assert cli.main(["bench", "--infotaxis-step", "--infotaxis-flights", "0"]) == 2
    assert "--infotaxis-flights must be >= 1" in capsys.readouterr().err


def test_bench_field_flights_reports_each_flights_ratio_and_cpu(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from plume_pilot.bench import field_flight

    flown = []

    def fake_full_loop(flight, out, mode, speed, radius_m):  # the real one is a SITL flight
        flown.append((flight.index, flight.seed, mode))
        return {"sim_s": 100.0 * (flight.index + 1), "outcome": "arrived"}

    monkeypatch.setattr(field_flight, "fly_full_loop", fake_full_loop)
    res = field_flight.bench_field_flights(3, seed=9500)
    assert flown == [(0, 9500, "lockstep"), (1, 9501, "lockstep"), (2, 9502, "lockstep")]
    assert res["vehicle time per flight, median (s)"] == 200.0
    assert res["real-time ratio, median (x)"] > 0
    assert res["outcomes"] == "arrived, arrived, arrived"
    assert cli.main(["bench", "--field-flights", "0"]) == 2
    assert "--field-flights must be >= 1" in capsys.readouterr().err


def test_bench_infotaxis_speed_measures_both_side_by_side(capsys: pytest.CaptureFixture) -> None:
    from plume_pilot.bench.infotaxis_speed import bench_infotaxis_speed

    r = bench_infotaxis_speed(1, 6, time_limit_s=8.0, nav_steps=40, repeats=1)
    for k in (
        "infotaxis compiled flier-steps/s (wall, median)",
        "cast-and-surge Navigator flier-steps/s (wall, median)",
    ):
        assert r[k] > 0
    assert r["compiled / numpy (wall)"] > 0 and r["infotaxis batch CPU (s)"] > 0
    # The belief dominates a flier's state: 960 cells of float64, 7.7 kB.
    assert 7.68 <= r["navigator state per flier (kB)"] < 9.0
    assert cli.main(["bench", "--infotaxis-speed", "--infotaxis-repeats", "0"]) == 2
    assert "--infotaxis-repeats must be >= 1" in capsys.readouterr().err
