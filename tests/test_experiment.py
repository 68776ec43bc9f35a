"""The Monte-Carlo runner: end to end, determinism across workers/batching, resume, bad files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.experiment import (
    ExperimentSpec,
    StartRegion,
    load_spec,
    make_batches,
    resolve_groups,
    run_batch,
    run_experiment,
)
from plume_pilot.metrics import flight_metrics
from plume_pilot.navigation import Navigator, NavigatorParams, flier_seeds
from sim.config import WorldConfig
from sim.plume import PuffField, reference_concentration
from sim.wind import WindField

SMALL = """\
name: small
sweep:
  wind.turbulence_intensity: [0.05, 0.30]
n_fields: 3
fliers_per_field: 12
radii_m: [0.15, 0.25]
start: {x_min_m: 6.0, x_max_m: 12.0, y_half_width_m: 1.5}
time_limit_s: 60.0
fields_per_batch: 2
seed: 7
"""


def _write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _run(path: Path, out: Path, **kw) -> Path:
    """What ``plume-pilot experiment FILE --out OUT`` does for one file."""
    spec, groups = load_spec(path)
    return run_experiment(spec, groups, out, **kw)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("small")
    f = _write(d, SMALL)
    return _run(f, d / "out", workers=1)


def test_end_to_end_outputs_exist_and_counts_add_up(small_run: Path) -> None:
    for name in (
        "flights.csv",
        "summary.json",
        "table1.md",
        "table1.csv",
        "REPRODUCTION.md",
        "fig2_velocity_field.png",
        "fig2_velocity_field.csv",
        "fig4_paths.png",
        "fig4_paths.csv",
        "fig5_success_vs_ti.png",
        "fig5_success_vs_ti.csv",
        "fig6_lateral_deviation_pdf.png",
        "fig6_lateral_deviation_pdf.csv",
    ):
        assert (small_run / name).stat().st_size > 0, name
    all_rows = _rows(small_run / "flights.csv")
    # Every flier twice: with the strategy, and as its straight-upwind baseline twin.
    assert len(all_rows) == 2 * 2 * 3 * 12
    assert len({(r["group"], r["field"], r["flier"], r["baseline"]) for r in all_rows}) == len(all_rows)
    rows = [r for r in all_rows if r["baseline"] == "False"]
    base = {(r["group"], r["field"], r["flier"]): r for r in all_rows if r["baseline"] == "True"}
    # Same fields, starts and sensor: the twins start at the same place and moment.
    for r in rows:
        b = base[(r["group"], r["field"], r["flier"])]
        same = ("x0_m", "y0_m", "started", "t_start_s")
        assert [b[k] for k in same] == [r[k] for k in same]
    summary = json.loads((small_run / "summary.json").read_text())
    assert summary["config"]["seed"] == 7
    assert summary["config"]["experiment"]["sweep"] == {"wind.turbulence_intensity": [0.05, 0.30]}
    assert len(summary["groups"]) == 2 * 2  # groups x radii
    for e in summary["groups"]:
        grp = [r for r in rows if int(r["group"]) == e["group"]]
        started = [r for r in grp if r["started"] == "True"]
        assert e["n_fliers"] == len(grp) == 36
        assert e["n_flights"] + e["n_never_started"] == e["n_fliers"]
        assert e["n_flights"] == len(started)
        col = f"success_r{e['radius_m']:g}m"
        n_ok = sum(r[col] == "True" for r in started)
        assert e["n_success"] == n_ok
        assert e["success_rate"] == pytest.approx(n_ok / len(started))
        # Never-started fliers are not flights: they never succeed and have no metrics.
        for r in grp:
            if r["started"] == "False":
                assert r[col] == "False" and r["crossed"] == "False" and r["t_start_s"] == "nan"
        assert e["n_crossed"] + e["n_not_crossed_by_time_limit"] == e["n_flights"]
        assert len(e["success_field_rates"]) <= 3
        if len(e["success_field_rates"]) > 1:
            assert e["success_sd"] == pytest.approx(np.std(e["success_field_rates"], ddof=1))
        # The baseline flown beside it, and the gain with its bootstrap interval.
        b_ok = sum(base[(r["group"], r["field"], r["flier"])][col] == "True" for r in started)
        assert e["baseline_success_rate"] == pytest.approx(b_ok / len(started))
        assert e["gain_over_baseline"] == pytest.approx(e["success_rate"] - e["baseline_success_rate"])
        lo, hi = e["gain_ci95"]
        assert lo <= e["gain_over_baseline"] + 1e-12 and e["gain_over_baseline"] <= hi + 1e-12
    # The wide start region leaves low-TI fliers outside the plume: they must be counted.
    low = next(e for e in summary["groups"] if e["params"]["wind.turbulence_intensity"] == 0.05)
    assert low["n_never_started"] > 0
    # Success at a larger radius can only be higher.
    for g in (0, 1):
        s = {e["radius_m"]: e["success_rate"] for e in summary["groups"] if e["group"] == g}
        assert s[0.15] <= s[0.25]


def test_table1_and_figure_csvs_parse(small_run: Path) -> None:
    t = _rows(small_run / "table1.csv")
    params = {r["parameter"] for r in t}
    assert {
        "trajectory_length_m",
        "flight_time_s",
        "search_time_s",
        "lateral_deviation",
        "search_cycles",
        "counter_turns",
    } <= params
    assert {r["column"] for r in t} == {"0.05", "0.3"}
    f5 = _rows(small_run / "fig5_success_vs_ti.csv")
    assert len(f5) == 2 * 2
    summary = json.loads((small_run / "summary.json").read_text())
    for r in f5:
        e = next(
            e
            for e in summary["groups"]
            if e["radius_m"] == float(r["radius_m"])
            and e["params"]["wind.turbulence_intensity"] == float(r["wind.turbulence_intensity"])
        )
        assert float(r["success_rate"]) == pytest.approx(e["success_rate"])
    md = (small_run / "REPRODUCTION.md").read_text()
    assert "Table 1" in md and "9.68" in md  # the paper's value beside ours
    assert "Success decreases with turbulence" in md


def test_workers_do_not_change_results(tmp_path: Path, small_run: Path) -> None:
    # The batching (fields_per_batch) is part of the experiment and is not varied here:
    # puffs retire on a bound over a batch's fields, so over long flights it can matter.
    f = _write(tmp_path, SMALL)
    _run(f, tmp_path / "w2", workers=2)
    assert (tmp_path / "w2" / "flights.csv").read_bytes() == (small_run / "flights.csv").read_bytes()


def test_resume_after_interruption_equals_uninterrupted(tmp_path: Path, small_run: Path) -> None:
    spec, groups = load_spec(_write(tmp_path, SMALL))
    out = tmp_path / "int"
    run_experiment(spec, groups, out, workers=1, stop_after_batches=2)
    assert not (out / "summary.json").exists()
    # Batches of group 0: fields (0, 1) and (2,): both kept, nothing of group 1.
    rows = _rows(out / "flights.csv")
    assert len(rows) == 2 * 3 * 12 and {r["group"] for r in rows} == {"0"}
    # A kill in the middle of the append leaves a partial row behind: resume must drop it.
    with open(out / "flights.csv", "a") as fh:
        fh.write("small,1,0.3,2,123,4,7.5,0.1,Tr")
    _run(tmp_path / "exp.yaml", out, workers=2, resume=True)
    assert (out / "flights.csv").read_bytes() == (small_run / "flights.csv").read_bytes()
    a = json.loads((out / "summary.json").read_text())
    b = json.loads((small_run / "summary.json").read_text())
    for k in ("wall_time_s", "compute_s"):
        a.pop(k)
        b.pop(k)
    assert a == b


def test_resume_refuses_another_seed(tmp_path: Path) -> None:
    f = _write(tmp_path, SMALL.replace("n_fields: 3", "n_fields: 1"))
    out = tmp_path / "o"
    spec, groups = load_spec(f)
    run_experiment(spec, groups, out, workers=1, stop_after_batches=1)
    with pytest.raises(ConfigError, match="different experiment file or seed"):
        run_experiment(spec, groups, out, seed=8, resume=True)


def test_seed_changes_results(tmp_path: Path) -> None:
    spec = ExperimentSpec(
        name="s",
        sweep={"wind.turbulence_intensity": [0.3]},
        n_fields=1,
        fliers_per_field=6,
        time_limit_s=20.0,
        start=StartRegion(6, 8, 0.3),
    )
    groups = resolve_groups(spec)
    b = make_batches(spec, groups)[0]
    r1 = run_batch(spec, groups[0], b, seed=1)["rows"]
    r1b = run_batch(spec, groups[0], b, seed=1)["rows"]
    r2 = run_batch(spec, groups[0], b, seed=2)["rows"]
    assert repr(r1) == repr(r1b)  # repr: NaN (no crossing) compares equal to itself
    assert [r["x0_m"] for r in r1] != [r["x0_m"] for r in r2]


def _brute_force_batch(spec: ExperimentSpec, world: WorldConfig, seed: int) -> list[dict]:
    """An independent scalar re-implementation of one field: per-flier loop, brute-force
    detection, one single-flier navigator per flier, trajectories kept in lists."""
    n = spec.fliers_per_field
    wind_ss, start_ss, nav_ss = np.random.SeedSequence(seed, spawn_key=(0, 0)).spawn(3)
    wind = WindField(world.wind, [np.random.default_rng(wind_ss)], spec.time_limit_s)
    puffs = PuffField(world.plume, wind)
    r = np.random.default_rng(start_ss)
    x = r.uniform(spec.start.x_min_m, spec.start.x_max_m, n)
    y = r.uniform(-spec.start.y_half_width_m, spec.start.y_half_width_m, n)
    seeds = flier_seeds(np.random.default_rng(nav_ss), n)
    navs = [Navigator(NavigatorParams(), seeds[i : i + 1]) for i in range(n)]
    pos = [[(x[i], y[i])] for i in range(n)]
    t_start: list[float | None] = [None] * n
    done = [False] * n
    dt = world.dt_s
    steps = int(spec.time_limit_s / dt + 1e-9)
    for k in range(steps):
        t = k * dt
        w = wind.velocity(t, np.array([[p[-1] for p in pos]]))[0]
        for i in range(n):
            if done[i]:
                pos[i].append(pos[i][-1])
                continue
            det = reference_concentration(puffs, 0, np.array(pos[i][-1]), 0.0) >= puffs.threshold
            v = navs[i].step(t, np.array([det]), w[i : i + 1]).velocity_m_s[0]
            if det and t_start[i] is None:
                t_start[i] = t
            px, py = pos[i][-1]
            nx, ny = px + v[0] * dt, py + v[1] * dt
            if t_start[i] is not None and px > 0 >= nx:
                done[i] = True
            pos[i].append((nx, ny))
        puffs.step(dt)
    t_axis = np.arange(steps + 1) * dt
    out = []
    for i in range(n):
        m = flight_metrics(t_axis, np.array(pos[i]), t_start[i])
        out.append(
            {
                "started": m.started,
                "crossed": m.crossed,
                "crossing_y_m": m.crossing_y_m,
                "trajectory_length_m": m.trajectory_length_m,
                "counter_turns": navs[i].counters()["counter_turns"][0],
            }
        )
    return out


def test_vectorised_runner_matches_scalar_brute_force() -> None:
    spec = ExperimentSpec(
        name="bf",
        sweep={"wind.turbulence_intensity": [0.3]},
        n_fields=1,
        fliers_per_field=6,
        time_limit_s=40.0,
        start=StartRegion(6.0, 7.0, 0.3),
    )
    groups = resolve_groups(spec)
    rows = run_batch(spec, groups[0], make_batches(spec, groups)[0], seed=3)["rows"]
    fast = [r for r in rows if not r["baseline"]]
    slow = _brute_force_batch(spec, groups[0].world, seed=3)
    assert any(r["started"] for r in slow) and any(r["crossed"] for r in slow)
    for a, b in zip(fast, slow, strict=True):
        assert a["started"] == b["started"]
        assert a["crossed"] == b["crossed"]
        assert a["trajectory_length_m"] == pytest.approx(b["trajectory_length_m"], rel=1e-9, abs=1e-12)
        if b["crossed"]:
            assert a["crossing_y_m"] == pytest.approx(b["crossing_y_m"], rel=1e-9)
        # Counters frozen at the crossing (the brute force stops stepping a crossed flier).
        assert a["counter_turns"] == b["counter_turns"]


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("sweep: {wind.turbulance_intensity: [0.1]}\n", "sweep.wind.turbulance_intensity"),
        ("sweep: {wnd.turbulence_intensity: [0.1]}\n", "sweep.wnd.turbulence_intensity"),
        ("sweep: {wind.turbulence_intensity: [-0.1]}\n", "sweep.wind.turbulence_intensity"),
        ("sweep: {wind.turbulence_intensity: 0.1}\n", "sweep.wind.turbulence_intensity"),
        ("sweep: {navigator.counter_s: [0]}\n", "sweep.navigator.counter_s"),
        ("fixed: {navigator.strategy: zigzag}\n", "fixed.navigator.strategy"),
        ("n_feilds: 3\n", "n_feilds"),
        ("start: {x_min_m: 6, y_half_width: 1}\n", "start.y_half_width"),
        ("fliers_per_field: 0\n", "fliers_per_field"),
        ("radii_m: [0.2, zero]\n", "radii_m[1]"),
        # The threshold is the sensor's, not the plume's.
        ("fixed: {plume.threshold: 0.1}\n", "fixed.plume.threshold"),
        ("sensor: {threshold: -1}\n", "sensor.threshold"),
        ("sweep: {sensor.threshold: [0.1, 0]}\n", "sweep.sensor.threshold"),
        ("sweep: {sensor.min_hits: [0]}\n", "sweep.sensor.min_hits"),
        ("sweep: {sensor.thresold: [0.1]}\n", "sweep.sensor.thresold"),
    ],
)
def test_malformed_file_names_file_and_key(tmp_path: Path, text: str, key: str) -> None:
    f = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_spec(f)
    assert str(f) in str(e.value) and key in str(e.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_spec(tmp_path / "nope.yaml")


def test_paper_files_load_and_hold_enough_flights() -> None:
    total = 0
    files = sorted(Path(__file__).resolve().parents[1].glob("missions/paper/*.yaml"))
    assert {f.stem for f in files} >= {"ti_sweep", "meandering", "gusts", "internal_counter"}
    for f in files:
        spec, groups = load_spec(f)
        total += len(groups) * spec.n_fields * spec.fliers_per_field
        # Only what is swept differs from the shared parameter set.
        for g in groups:
            assert g.world.plume == WorldConfig().plume
            assert g.world.dt_s == WorldConfig().dt_s
    assert total >= 20_000
    spec, groups = load_spec(next(f for f in files if f.stem == "internal_counter"))
    assert [g.navigator.strategy.value for g in groups].count("crossing_time") == 1
    assert groups[-1].reference


class _Stream:
    def __init__(self, tty: bool) -> None:
        self.tty, self.text = tty, ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def test_progress_plain_lines_off_terminal_and_bar_on_terminal() -> None:
    from plume_pilot.running.progress import Progress

    plain = _Stream(tty=False)
    now = [0.0]
    p = Progress(10, stream=plain, min_interval_s=0.0, clock=lambda: now[0])
    p.start(4)  # e.g. resumed with 4 flights already done
    now[0] = 40.0  # the first flights end after the start-up (e.g. compiling the kernel)
    p.update(1)
    now[0] = 41.0
    p.update(2)  # 2 flights in the 1 s since the first report: 2 flights/s, 3 to go
    now[0] = 42.0
    p.update(3)
    lines = plain.text.splitlines()
    assert "\r" not in plain.text
    assert lines[0] == "4/10 flights" and lines[-1].startswith("10/10 flights")
    # No rate (so no ETA) until there is one to base it on: not from the start-up, which
    # includes the workers' start and the kernel's compilation.
    assert lines[1] == "5/10 flights"
    assert lines[2] == "7/10 flights      2.0 flights/s  ETA     2s"
    assert "flights/s" in lines[-1] and lines[-1].endswith("done")
    bar = _Stream(tty=True)
    p = Progress(10, stream=bar)
    p.start(0)
    p.update(5)
    p.update(5)
    assert bar.text.count("\r") == 3 and "[" + "#" * 30 + "]" in bar.text and bar.text.endswith("\n")


def test_progress_reported_by_batches_adds_up() -> None:
    spec = ExperimentSpec(
        name="p",
        sweep={"wind.turbulence_intensity": [0.3]},
        n_fields=2,
        fliers_per_field=4,
        time_limit_s=15.0,
        start=StartRegion(1.0, 2.0, 0.2),
    )
    groups = resolve_groups(spec)
    counts: list[int] = []
    run_batch(spec, groups[0], make_batches(spec, groups)[0], seed=5, on_progress=counts.append)
    # Eight fliers, flown with the strategy and as the baseline.
    assert sum(counts) == 2 * 8 and all(c > 0 for c in counts)


def test_two_key_sweep_plots_one_line_per_other_value(tmp_path: Path) -> None:
    text = (
        SMALL.replace(
            "  wind.turbulence_intensity: [0.05, 0.30]\n",
            "  plume.spread_coeff: [0.1, 0.2]\n  wind.turbulence_intensity: [0.05, 0.30]\n",
        )
        .replace("n_fields: 3", "n_fields: 1")
        .replace("fliers_per_field: 12", "fliers_per_field: 4")
    )
    out = tmp_path / "out"
    _run(_write(tmp_path, text), out, workers=1)
    rows = _rows(out / "success_vs_spread_coeff.csv")
    summary = json.loads((out / "summary.json").read_text())
    # One row per group at the largest radius, keyed by the other swept value.
    assert len(rows) == 4
    for r in rows:
        g = next(
            e
            for e in summary["groups"]
            if e["radius_m"] == 0.25
            and e["params"]["plume.spread_coeff"] == float(r["plume.spread_coeff"])
            and e["params"]["wind.turbulence_intensity"] == float(r["wind.turbulence_intensity"])
        )
        assert float(r["success_rate"]) == pytest.approx(g["success_rate"])
    assert (out / "success_vs_spread_coeff.png").read_bytes()[:4] == b"\x89PNG"


def _outputs(d: Path) -> dict[str, object]:
    summary = json.loads((d / "summary.json").read_text())
    for k in ("wall_time_s", "compute_s"):
        summary.pop(k, None)
    files = {n: (d / n).read_bytes() for n in ("flights.csv", "table1.csv", "table1.md")}
    return {**files, "summary": summary}


def test_several_experiments_in_one_pool_give_each_ones_own_bytes(tmp_path: Path) -> None:
    """``run_experiments`` (one pool, each world's virtual plume measured once as a task of its
    own, batches largest first across files, each report written as its file completes) gives
    every file the bytes of its own ``run_experiment`` in one process."""
    from plume_pilot.experiment import run_experiments

    virtual = SMALL.replace(", y_half_width_m: 1.5", "").replace("time_limit_s: 60.0", "time_limit_s: 20.0")
    texts = {
        "a": virtual,
        # Shares the TI 0.30 world with "a" (measured once), has one of its own, and batches
        # of another size.
        "b": virtual.replace("name: small", "name: other")
        .replace("[0.05, 0.30]", "[0.30, 0.20]")
        .replace("fields_per_batch: 2", "fields_per_batch: 3"),
    }
    specs = {k: load_spec(_write(tmp_path, t, f"{k}.yaml")) for k, t in texts.items()}
    from plume_pilot.experiment.run import forget_measurements

    alone = {}
    for k, (spec, groups) in specs.items():
        forget_measurements()
        alone[k] = _outputs(run_experiment(spec, groups, tmp_path / "alone" / k, workers=1))
    forget_measurements()
    items = [(spec, groups, tmp_path / "pool" / k) for k, (spec, groups) in specs.items()]
    dirs = run_experiments(items, workers=2)
    assert [d.name for d in dirs] == ["a", "b"]
    for k in specs:
        assert _outputs(tmp_path / "pool" / k) == alone[k]
    # Interrupted after two batches over both, then resumed: the same bytes again.
    forget_measurements()
    part = [(spec, groups, tmp_path / "resumed" / k) for k, (spec, groups) in specs.items()]
    run_experiments(part, workers=2, stop_after_batches=2)
    assert not (tmp_path / "resumed" / "b" / "summary.json").exists()
    run_experiments(part, workers=2, resume=True)
    for k in specs:
        assert _outputs(tmp_path / "resumed" / k) == alone[k]


class _PlainBackend:
    """A backend with only ``run`` (no jobs): tasks in this process, in order."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    def run(self, fn, tasks, on_result, on_progress, interrupts) -> None:
        self.calls.append(len(tasks))
        for t in tasks:
            on_result(fn(*t, on_progress=on_progress))


def test_a_backend_without_jobs_gets_the_measurements_first(tmp_path: Path) -> None:
    from plume_pilot.experiment.run import forget_measurements

    text = SMALL.replace(", y_half_width_m: 1.5", "").replace("time_limit_s: 60.0", "time_limit_s: 10.0")
    f = _write(tmp_path, text)
    forget_measurements()
    want = _outputs(_run(f, tmp_path / "here", workers=1))
    forget_measurements()
    b = _PlainBackend()
    assert _outputs(_run(f, tmp_path / "plain", backend=b)) == want
    assert b.calls == [2, 4]  # two worlds measured, then the four batches


def test_batches_of_experiments_with_costlier_reports_run_first(tmp_path: Path, monkeypatch) -> None:
    """Among equal batches, the TI sweep's (four figures) are handed out before the
    meandering sweep's (two, and its half of Fig. 7), whatever the order of the files; and
    the weight the runner orders by is the number of figures each report draws."""
    from plume_pilot import report
    from plume_pilot.experiment import run

    short = SMALL.replace("n_fields: 3", "n_fields: 2")
    meander = short.replace("name: small", "name: meander").replace(
        "wind.turbulence_intensity: [0.05, 0.30]", "wind.meander_amplitude_m_s: [0.0, 0.1]"
    )
    specs = [load_spec(_write(tmp_path, t, f"{n}.yaml")) for n, t in (("m", meander), ("t", short))]
    order = []

    def record(jobs, workers, keep, on_progress, interrupts) -> None:
        order.extend(j.key for j in jobs if j.key[0] == "batch")
        run._here(jobs, keep, on_progress, interrupts)

    monkeypatch.setattr(run, "run_jobs_in_workers", record)
    dirs = run.run_experiments([(s, g, tmp_path / s.name) for s, g in specs], workers=2)
    assert [k[1] for k in order] == [1, 1, 0, 0]
    for (spec, _), d in zip(specs, dirs, strict=True):
        shares_fig7 = list(spec.sweep)[0] in (report.MEANDER_KEY, report.GUST_KEY)
        assert len(list(d.glob("*.png"))) + shares_fig7 == report.report_weight(list(spec.sweep))


def test_the_combined_report_draws_fig7_once_meandering_and_gusts_are_in(tmp_path: Path) -> None:
    """Fig. 7 is drawn as soon as its two experiments' reports are written, while a third
    still flies; REPRODUCTION.md at the end is the one ``write_combined`` gives."""
    from plume_pilot import report
    from plume_pilot.experiment import run

    short = SMALL.replace("n_fields: 3", "n_fields: 2")
    texts = {
        "meander": short.replace(
            "wind.turbulence_intensity: [0.05, 0.30]", "wind.meander_amplitude_m_s: [0.0, 0.1]"
        ),
        "gust": short.replace("wind.turbulence_intensity: [0.05, 0.30]", "wind.gust_amplitude: [0.0, 0.3]"),
        "ti": short,
    }
    specs = [
        load_spec(_write(tmp_path, t.replace("name: small", f"name: {n}"), f"{n}.yaml"))
        for n, t in texts.items()
    ]
    out = tmp_path / "all"
    combined = report.CombinedReport(out)
    seen = []

    def reported(d: Path) -> None:
        combined.add(d)
        seen.append((d.name, (out / "fig7_meandering_gusts.png").exists()))

    dirs = run.run_experiments([(s, g, out / s.name) for s, g in specs], workers=1, on_reported=reported)
    # The TI sweep's batches run first (the costliest report), then meandering's and gusts'
    # (in file order); Fig. 7 is drawn once the second of those is in.
    assert seen == [("ti", False), ("meander", False), ("gust", True)]
    combined.finish(dirs)
    got = {p: (out / p).read_bytes() for p in ("REPRODUCTION.md", "fig7_meandering_gusts.png")}
    report.write_combined(out, dirs)
    assert got == {p: (out / p).read_bytes() for p in got}
