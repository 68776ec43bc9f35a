"""The experiment runner's bench: speed and memory, measured side by side in one run.

* flier-steps per second of the vectorised runner step (``experiment.advance``: F fields x N
  fliers in one numpy step) and of a brute-force reference on the *same seeded field in the
  same state*: a plain Python loop over fliers, each detection a per-puff sum
  (``sim.plume.reference_concentration``) and each flier its own single-flier navigator step.
  Both start from a deep copy of one warmed-up field, and their positions after the brute
  force's steps are compared (they must agree), so the ratio compares equal work.
* peak memory (max resident set size of this process and of the sweep's worker processes).
* wall time of the full paper sweep: every ``missions/paper/*.yaml`` run with all cores.

Benchmarks never run in tests with real sizes; tests use a tiny size and assert nothing
about time.
"""

from __future__ import annotations

import copy
import resource
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from plume_common.dataconf import ConfigError
from plume_pilot import report
from plume_pilot.experiment import (
    ExperimentSpec,
    FieldWorld,
    StartRegion,
    advance,
    build_fields,
    load_spec,
    resolve_groups,
    run_experiments,
)
from plume_pilot.navigation import Navigator
from plume_pilot.running.progress import Progress
from sim import kernels
from sim.plume import reference_concentration


def _warm_field(
    n_fields: int, n_fliers: int, warm_s: float, seed: int
) -> tuple[FieldWorld, np.ndarray, float, float]:
    """A seeded TI 0.15 field (shared defaults) with fliers placed and puffs already
    filling the start region; returns (world, positions (F*N, 2), t, dt)."""
    # A fixed start region: the fliers are placed in the plume below, so measuring the
    # virtual plume (for the starts) would be wasted work.
    spec = ExperimentSpec(
        name="bench", n_fields=n_fields, fliers_per_field=n_fliers, start=StartRegion(y_half_width_m=0.3)
    )
    g = resolve_groups(spec)[0]
    fw = build_fields(g.world, g.navigator, seed, 0, tuple(range(n_fields)), n_fliers, spec.start, 300.0)
    dt = g.world.dt_s
    n_warm = int(round(warm_s / dt))
    for _ in range(n_warm):
        fw.puffs.step(dt)
    # Fliers in the plume (y within +-0.3 m) so detections and navigation happen.
    rng = np.random.default_rng(seed)
    xy = np.stack([rng.uniform(6, 20, n_fields * n_fliers), rng.uniform(-0.3, 0.3, n_fields * n_fliers)], 1)
    return fw, xy, n_warm * dt, dt


def _brute_step(fw: FieldWorld, navs: list[Navigator], t_s: float, xy: np.ndarray, dt_s: float) -> np.ndarray:
    """The reference: per flier, a per-puff detection sum and a one-flier navigator step."""
    nf = fw.wind.n_fields
    n = xy.shape[0] // nf
    # Wind drawn as the runner draws it, so both consume the field's stream identically.
    wind = fw.wind.velocity(t_s, xy.reshape(nf, n, 2)).reshape(-1, 2)
    thr = fw.detector.threshold
    new = np.empty_like(xy)
    for i in range(xy.shape[0]):
        det = reference_concentration(fw.puffs, i // n, xy[i], 0.0) >= thr
        v = navs[i].step(t_s, np.array([det]), wind[i : i + 1]).velocity_m_s[0]
        new[i, 0] = xy[i, 0] + v[0] * dt_s
        new[i, 1] = xy[i, 1] + v[1] * dt_s
    fw.puffs.step(dt_s)
    return new


def bench_runner(
    n_fields: int = 10,
    n_fliers: int = 100,
    steps: int = 200,
    brute_steps: int = 3,
    warm_s: float = 80.0,
    seed: int = 1,
    backends: tuple[str, ...] = ("compiled", "numpy"),
) -> dict[str, Any]:
    """Vectorised (with each concentration backend of ``sim.kernels``) vs brute-force
    flier-steps/s on the same seeded field."""
    was = kernels.backend()
    runs = {}
    try:
        for b in backends:
            kernels.set_backend(b)
            runs[b] = _bench_runner(n_fields, n_fliers, steps, brute_steps, warm_s, seed)
    finally:
        kernels.set_backend(was)
    first = runs[backends[0]]
    res: dict[str, Any] = {"fields x fliers": first["fields x fliers"]}
    brute = first["brute"]
    for b, r in runs.items():
        tag = "" if b == "compiled" else f", {b} reference kernel"
        res[f"vectorised flier-steps/s{tag or ' (median of steps)'}"] = r["vec"]
    res["brute-force flier-steps/s (median of steps)"] = brute
    for b, r in runs.items():
        res["speed-up (vectorised / brute force)" if b == "compiled" else f"speed-up, {b} / brute force"] = (
            r["vec"] / brute
        )
    if {"compiled", "numpy"} <= set(runs):
        res["compiled / numpy vectorised step"] = runs["compiled"]["vec"] / runs["numpy"]["vec"]
        res["same positions, compiled vs numpy, all steps"] = bool(
            np.array_equal(runs["compiled"]["xy"], runs["numpy"]["xy"])
        )
    res["same positions after brute-force steps"] = all(r["same"] for r in runs.values())
    if "compiled" in runs:
        fused_rate = _fused_rate(n_fields, n_fliers, steps, warm_s, seed)
        res["fused batch loop flier-steps/s (both passes)"] = fused_rate
        res["speed-up (fused loop / brute force)"] = fused_rate / brute
    return res


_FUSED_REPEATS = 5


def _fused_rate(n_fields: int, n_fliers: int, steps: int, warm_s: float, seed: int) -> float:
    """Flier-steps/s of the compiled batch loop (``experiment.fused``: a strategy pass and its
    upwind twins) from the same warmed field and in-plume positions as the brute force, over
    ``steps`` steps, retirement and exact re-summations included (it runs the whole loop, so
    the rate is wall time over all steps, not a median step). The loop is flown
    ``_FUSED_REPEATS`` times and the median taken: a single 0.1 s run moved by ±40 % from run
    to run (the first also faults in the trajectory buffer that later batches reuse)."""
    from plume_pilot.experiment import batch, fused
    from plume_pilot.experiment.env import Observation, sense

    fw0, xy0, t0, dt = _warm_field(n_fields, n_fliers, warm_s, seed)
    navs = (fw0.navigator.params, batch.baseline_navigator(fw0.navigator.params))
    walls = []
    for n in (2,) + (steps,) * _FUSED_REPEATS:  # the first call loads the compiled loop
        fw = copy.deepcopy(fw0)
        frozen = np.zeros(xy0.shape[0], dtype=bool)
        wind, conc = sense(fw.env.flier_wind, fw.puffs, fw.field_of, t0, xy0, frozen)
        fw.obs = Observation(t0, xy0.copy(), wind, conc)
        tic = time.perf_counter()
        fused.fly_both(fw, navs, n, 0)
        walls.append(time.perf_counter() - tic)
    return 2 * xy0.shape[0] * steps / statistics.median(walls[1:])


def _bench_runner(
    n_fields: int, n_fliers: int, steps: int, brute_steps: int, warm_s: float, seed: int
) -> dict[str, Any]:
    fw0, xy0, t0, dt = _warm_field(n_fields, n_fliers, warm_s, seed)
    k_all = xy0.shape[0]
    done = np.zeros(k_all, dtype=bool)

    # Each step is timed on its own; rates are from the median step, so one scheduler
    # hiccup cannot move the figure.
    fw_v = copy.deepcopy(fw0)
    xy = xy0.copy()
    vec_steps = []
    for k in range(steps):
        tic = time.perf_counter()
        _, xy = advance(fw_v, t0 + k * dt, xy, done, dt)
        vec_steps.append(time.perf_counter() - tic)

    # Agreement: the first brute_steps of both paths from the same copy.
    fw_a, fw_b = copy.deepcopy(fw0), copy.deepcopy(fw0)
    xa = xy0.copy()
    for k in range(brute_steps):
        _, xa = advance(fw_a, t0 + k * dt, xa, done, dt)
    seeds = fw_b.navigator.state.seeds
    navs = [Navigator(fw_b.navigator.params, seeds[i : i + 1]) for i in range(k_all)]
    xb = xy0.copy()
    brute = []
    for k in range(brute_steps):
        tic = time.perf_counter()
        xb = _brute_step(fw_b, navs, t0 + k * dt, xb, dt)
        brute.append(time.perf_counter() - tic)
    return {
        "fields x fliers": f"{n_fields} x {n_fliers} (TI 0.15, puffs {fw0.puffs.n_puffs}, t = {t0:.0f} s)",
        "vec": k_all / float(np.median(vec_steps)),
        "brute": k_all / float(np.median(brute)),
        "same": bool(np.array_equal(xa, xb)),
        "xy": xy,
    }


def bench_sweep(
    paper_dir: Path,
    workers: int | None,
    out_dir: Path | None = None,
    kernel: str | None = None,
    repeats: int = 1,
) -> dict[str, Any]:
    """Wall time of every experiment file in ``paper_dir``, all outputs included; ``kernel``:
    the concentration backend (``sim.kernels``) of this run and its forked workers. With
    ``repeats`` > 1 the sweep runs that many times and the medians are reported beside each
    run's figures: on a shared machine one run's wall time moves by 10 % from run to run."""
    from plume_pilot.experiment.run import forget_measurements

    was = kernels.backend()
    if kernel is not None:
        kernels.set_backend(kernel)
    runs = []
    try:
        for _ in range(repeats):
            # Each sweep measures its worlds' virtual plumes itself (none carried over).
            forget_measurements()
            runs.append(_bench_sweep(paper_dir, workers, out_dir))
    finally:
        kernels.set_backend(was)
    if repeats == 1:
        return runs[0]
    res = dict(runs[0])
    for k in _PER_RUN:
        res[k] = statistics.median(r[k] for r in runs)
    res = {("median " + k if k in _PER_RUN else k): v for k, v in res.items()}
    res["runs"] = repeats
    res["wall time of each run (s)"] = ", ".join(f"{r['sweep wall time (s)']:.1f}" for r in runs)
    res["CPU time of each run (s)"] = ", ".join(
        f"{r['sweep CPU time, this process + workers (s)']:.1f}" for r in runs
    )
    return res


_PER_RUN = (
    "sweep wall time (s)",
    "sweep CPU time, this process + workers (s)",
    "cores busy on average",
    "flights/s",
)


def _bench_sweep(paper_dir: Path, workers: int | None, out_dir: Path | None) -> dict[str, Any]:
    files = sorted(Path(paper_dir).glob("*.yaml"))
    if not files:
        raise ConfigError("no experiment files (*.yaml)", source=str(paper_dir))
    loaded = [load_spec(f) for f in files]
    n = sum(len(g) * s.n_fields * s.fliers_per_field for s, g in loaded)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(out_dir) if out_dir else Path(tmp)
        tic = time.perf_counter()
        cpu0 = _cpu_s()
        # As `plume-pilot experiment FILE...` runs them: one pool for all the files.
        prog = Progress(2 * n, min_interval_s=30.0)
        combined = report.CombinedReport(base)
        items = [(s, g, base / s.name) for s, g in loaded]
        dirs = run_experiments(items, workers=workers, progress=prog, on_reported=combined.add)
        combined.finish(dirs)
        wall = time.perf_counter() - tic
        cpu = _cpu_s() - cpu0
    return {
        "files": ", ".join(f.stem for f in files),
        "flights": n,
        "sweep wall time (s)": wall,
        "sweep CPU time, this process + workers (s)": cpu,
        "cores busy on average": cpu / wall,
        "flights/s": n / wall,
    }


def _cpu_s() -> float:
    """User + system CPU of this process and its reaped children, s."""
    t = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        t += r.ru_utime + r.ru_stime
    return t


def peak_memory_mb() -> dict[str, float]:
    """Peak resident set size of this process and of its largest child (the sweep's workers)."""
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"peak RSS, this process (MB)": self_kb / 1024, "peak RSS, largest worker (MB)": child_kb / 1024}
