"""Running an experiment: its batches (``plume_pilot.experiment.batch``) in worker
processes or on a Dask cluster, with progress, into the results store
(``plume_pilot.experiment.store``); the Fig. 2 snapshot.

Reproducibility: field ``f`` of group ``g`` draws everything (wind/plume, start positions,
flier seeds) from ``SeedSequence(seed, spawn_key=(g, f))``, and a batch's rows depend only on
the seed and its fields, never on the process, backend or order that ran it, so results are
bit-identical for any ``workers`` and backend. The batching (``fields_per_batch``) is part
of the experiment: the puffs retire on a bound taken over the batch's fields
(``sim.retire``), so over long flights another batching can retire a puff at another step,
and the puffs' wind draws then shift. Batches (fixed slices of a group's fields) are
stored as they finish; ``resume`` runs only the missing batches and rebuilds the outputs.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plume_pilot import report
from plume_pilot.experiment import warm
from plume_pilot.experiment.batch import (
    FieldWorld,
    advance,
    baseline_navigator,
    build_fields,
    run_batch,
)
from plume_pilot.experiment.env import make_plume
from plume_pilot.experiment.spec import (
    Batch,
    ExperimentSpec,
    Group,
    field_seed_sequence,
    field_streams,
    make_batches,
    resolved_config,
)
from plume_pilot.experiment.start import measure_start_plume, start_plumes
from plume_pilot.experiment.store import Store, batch_csv
from plume_pilot.running.progress import Progress
from plume_pilot.running.workers import (
    Dep,
    Interrupts,
    Job,
    run_jobs_in_workers,
    warm_before_fork,
)
from plume_pilot.threshold import world_threshold
from sim import kernels
from sim.config import WorldConfig

__all__ = [
    "FieldWorld",
    "advance",
    "baseline_navigator",
    "build_fields",
    "run_batch",
    "run_experiment",
    "run_experiments",
]


def velocity_snapshot(
    world: WorldConfig,
    seed: int,
    group: int,
    t_s: float = 40.0,
    duration_s: float = 300.0,
    threshold: float | None = None,
) -> dict:
    """Fig. 2 data: the wind on a grid and the puff centres of field 0 of ``group`` at ``t_s``
    (``threshold``: the detector's, which decides when puffs retire; default the world's)."""
    thr = world_threshold(world) if threshold is None else threshold
    wind_ss = field_streams(field_seed_sequence(seed, group, 0))[0]
    wind, puffs = make_plume(world, [wind_ss], duration_s, thr)
    dt = world.dt_s
    for _ in range(int(round(t_s / dt))):
        puffs.step(dt)
    gx, gy = np.meshgrid(np.arange(0.0, 41.0, 2.0), np.arange(-3.0, 3.01, 0.5))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    vel = wind.velocity(puffs.t_s, grid[None])[0]
    snap = puffs.snapshot()
    return {
        "t_s": snap["t_s"],
        "grid_x_m": grid[:, 0],
        "grid_y_m": grid[:, 1],
        "u_m_s": vel[:, 0],
        "v_m_s": vel[:, 1],
        "puff_x_m": snap["xy"][0, :, 0],
        "puff_y_m": snap["xy"][0, :, 1],
        "puff_sigma_h_m": snap["sigma_h_m"],
    }


# -- experiments -------------------------------------------------------------------------------
def _run_batch_task(
    spec: ExperimentSpec,
    group: Group,
    batch: Batch,
    seed: int,
    plume: dict | None,
    columns: list[str],
    on_progress: Any,
) -> dict:
    """A worker's task (module level, so a spawned worker can import it); ``plume``: the
    summary of the group's measured virtual plume, the start region's width. The rows come
    back as flights.csv lines (``columns``), formatted here, beside the other workers, rather
    than by the one process collecting every batch (and a text is cheaper to send)."""
    widths = None if plume is None else (np.array(plume["x_m"]), np.array(plume["half_width_m"]))
    res = run_batch(spec, group, batch, seed, on_progress=on_progress, start_half_width=widths)
    res["csv"] = batch_csv(res.pop("rows"), spec, group, columns)
    return res


def _measure_task(
    world: WorldConfig, threshold: float, seed: int, x_min_m: float, x_max_m: float, on_progress: Any
) -> dict:
    """A worker's task: one world's virtual plume (``experiment.start``), as its summary."""
    return measure_start_plume(world, threshold, seed, x_min_m, x_max_m).summary()


@dataclass
class _Experiment:
    """One experiment of a run: its batches, store and what is left to do."""

    spec: ExperimentSpec
    groups: list[Group]
    seed: int
    cfg: dict
    batches: list[Batch]
    store: Store
    todo: list[Batch] = field(default_factory=list)
    reported: bool = False


def run_experiment(
    spec: ExperimentSpec,
    groups: list[Group],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    stop_after_batches: int | None = None,
    make_report: bool = True,
    backend: Any = None,
) -> Path:
    """Run (or complete, with ``resume``) an experiment into ``out_dir``; returns it.

    SIGINT or SIGTERM while it runs (when called from the main thread) stops it promptly:
    pending batches are dropped, the workers stopped, every finished batch kept, and
    :class:`~plume_pilot.running.workers.RunInterrupted` (a ``KeyboardInterrupt``)
    is raised; ``resume`` then completes the run to the same bytes.

    ``stop_after_batches`` ends the run after that many new batches (as an interruption
    would), leaving a resumable directory; used by the tests.

    ``backend``: where batches run instead of the local process pool, such as
    :class:`~plume_pilot.running.dask_backend.DaskBackend` (an object with
    ``run_jobs(jobs, on_result, on_progress, interrupts)``, or only
    ``run(fn, tasks, on_result, on_progress, interrupts)``); ``workers`` is then unused.
    """
    return run_experiments(
        [(spec, groups, out_dir)],
        workers=workers,
        seed=seed,
        resume=resume,
        progress=progress,
        stop_after_batches=stop_after_batches,
        make_report=make_report,
        backend=backend,
    )[0]


def run_experiments(
    items: Sequence[tuple[ExperimentSpec, list[Group], str | Path]],
    *,
    workers: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    stop_after_batches: int | None = None,
    make_report: bool = True,
    backend: Any = None,
    on_reported: Callable[[Path], None] | None = None,
) -> list[Path]:
    """:func:`run_experiment` of several experiments ``(spec, groups, out_dir)`` in one pool
    of workers; returns their directories. Each world's virtual plume is measured once (a
    task of its own, before the batches that need it), the batches then run largest first
    across all the experiments, and each experiment's outputs are written as soon as its
    last batch is in, while the workers go on with the others': no core waits for one
    experiment to end before the next starts. The outputs are those of one
    :func:`run_experiment` per item, byte for byte (a batch's rows depend only on its seed and
    fields). ``stop_after_batches`` counts batches over all the items, in their order.
    ``on_reported(out_dir)`` is called as each experiment's report is written (a report over
    several, ``report.CombinedReport``, draws what it can while the others fly)."""
    t0 = time.monotonic()
    exps = [_experiment(spec, groups, out_dir, seed) for spec, groups, out_dir in items]

    def kept() -> str:
        held = (f"{len(x.store.finished())} of {len(x.batches)} batches kept in {x.store.out}" for x in exps)
        return f"{', '.join(held)}; resume to complete the run"

    def close() -> None:
        for e in exps:
            e.store.close()

    with Interrupts() as interrupts:
        with interrupts.keeping(close, kept):
            _open(exps, resume, stop_after_batches)
            jobs, plume_of = _jobs(exps)
            prog, n_batches = _progress(exps, progress)

            def keep(job: Job, res: Any) -> None:
                if job.key[0] == "measure":
                    _MEASURED[plume_of[job.key]] = res
                    return
                e = exps[job.key[1]]
                e.store.add(res)
                if make_report and e.store.complete():
                    _reported(e, t0, on_reported)

            _fly_jobs(jobs, workers, n_batches, backend, keep, prog, interrupts)
    for e in exps:
        if not e.reported and e.store.complete():
            if make_report:
                _reported(e, t0, on_reported)
            else:
                e.store.assemble()
    return [e.store.out for e in exps]


def _reported(e: _Experiment, t0: float, on_reported: Callable[[Path], None] | None) -> None:
    _finish(e, t0)
    if on_reported is not None:
        on_reported(e.store.out)


def _fly_jobs(
    jobs: list[Job],
    workers: int | None,
    n_batches: int,
    backend: Any,
    keep: Callable,
    prog: Progress,
    interrupts: Any,
) -> None:
    """The jobs flown on the cluster, here (one worker) or in forked worker processes."""
    if workers is None:
        workers = os.cpu_count() or 1
    workers = max(1, min(workers, n_batches or 1))
    if backend is not None:
        _on_backend(backend, jobs, keep, prog.update, interrupts)
    elif workers == 1:
        _here(jobs, keep, prog.update, interrupts)
    elif jobs:
        # Forked workers inherit the compiled batch loop instead of each loading it.
        warm.warm_up()
        warm_before_fork(kernels.warm_up)
        run_jobs_in_workers(jobs, workers, keep, prog.update, interrupts)


def _experiment(
    spec: ExperimentSpec, groups: list[Group], out_dir: str | Path, seed: int | None
) -> _Experiment:
    s = spec.seed if seed is None else seed
    batches = make_batches(spec, groups)
    return _Experiment(
        spec, groups, s, resolved_config(spec, groups, s), batches, Store(out_dir, spec, groups, batches)
    )


def _open(exps: list[_Experiment], resume: bool, stop_after_batches: int | None) -> None:
    """Each experiment's store opened (resumed) and its batches still to fly, the first
    ``stop_after_batches`` over all of them in their order."""
    for e in exps:
        e.store.open(e.cfg, e.seed, resume)
    for e in exps:
        done = e.store.finished()
        e.todo = [b for b in e.batches if b.index not in done]
    if stop_after_batches is not None:
        left = stop_after_batches
        for e in exps:
            e.todo, left = e.todo[:left], max(0, left - len(e.todo))


def _progress(exps: list[_Experiment], progress: Progress | None) -> tuple[Progress, int]:
    """The run's progress (in fliers, the kept batches' counted as done) and its batch count."""
    # Every batch flies the strategy and the straight-upwind baseline.
    n_of = {
        (i, b.index): 2 * len(b.fields) * e.spec.fliers_per_field
        for i, e in enumerate(exps)
        for b in e.batches
    }
    todo_keys = {(i, b.index) for i, e in enumerate(exps) for b in e.todo}
    prog = progress or Progress(sum(n_of.values()))
    prog.start(sum(n for k, n in n_of.items() if k not in todo_keys))
    return prog, len(todo_keys)


def _jobs(exps: list[_Experiment]) -> tuple[list[Job], dict]:
    """The run's tasks: the virtual-plume measurements not yet made (one per world), then
    every batch, largest first (the last to finish are small), each waiting for its world's
    measurement; among equal batches, the experiments with the costlier reports first.
    Also: measurement job -> its ``_MEASURED`` key."""
    measures: list[Job] = []
    plume_of: dict = {}
    job_of: dict = {}
    batches: list[tuple] = []  # (sort key parts..., job)
    # Among equal batches, those of experiments with the costlier reports go first: the
    # last experiment to finish writes its report while the workers have nothing left.
    weight = [report.report_weight(list(e.spec.sweep)) for e in exps]
    for i, e in enumerate(exps):
        st = e.spec.start
        for b in e.todo:
            g = e.groups[b.group]
            plume: Any = None
            if st.uses_virtual_plume:
                k = _plume_key(e.spec, g, e.seed)
                if k in _MEASURED:
                    plume = _MEASURED[k]
                else:
                    if k not in job_of:
                        job_of[k] = ("measure", len(measures))
                        plume_of[job_of[k]] = k
                        args = (g.world, g.detector.filled_threshold, e.seed, st.x_min_m, st.x_max_m)
                        measures.append(Job(job_of[k], _measure_task, args))
                    plume = Dep(job_of[k])
            cost = len(b.fields) * e.spec.fliers_per_field * e.spec.time_limit_s
            batches.append(
                (
                    -cost,
                    -weight[i],
                    len(batches),
                    Job(
                        ("batch", i, b.index),
                        _run_batch_task,
                        (e.spec, g, b, e.seed, plume, e.store.columns),
                    ),
                )
            )
    return measures + [j for *_, j in sorted(batches, key=lambda t: t[:3])], plume_of


def _here(jobs: list[Job], keep: Any, on_progress: Any, interrupts: Interrupts) -> None:
    """The jobs in this process, in order (a job's dependencies come before it)."""
    results: dict = {}
    for job in jobs:
        res = job.fn(*job.resolved(results), on_progress=on_progress)
        if job.key[0] == "measure":
            results[job.key] = res
        with interrupts.deferred():
            keep(job, res)


def _on_backend(backend: Any, jobs: list[Job], keep: Any, on_progress: Any, interrupts: Interrupts) -> None:
    """The jobs on ``backend``: with their dependencies if it takes jobs, else the
    measurements first and then the batches, as plain tasks."""
    if hasattr(backend, "run_jobs"):
        backend.run_jobs(jobs, keep, on_progress, interrupts)
        return
    results: dict = {}
    for wave in ([j for j in jobs if not j.deps], [j for j in jobs if j.deps]):
        by_fn: dict = {}
        for j in wave:
            by_fn.setdefault(j.fn, []).append(j)
        for fn, js in by_fn.items():
            it = iter(js)

            def one(res: Any, it: Any = it) -> None:
                job = next(it)
                if job.key[0] == "measure":
                    results[job.key] = res
                keep(job, res)

            backend.run(fn, [j.resolved(results) for j in js], one, on_progress, interrupts)


def _finish(e: _Experiment, t0: float) -> None:
    """flights.csv in batch order, then the report (summary.json, tables, figures)."""
    e.store.close()
    e.store.assemble()
    e.reported = True
    spec, groups, seed = e.spec, e.groups, e.seed
    snap_group = _snapshot_group(groups)
    g = groups[snap_group]
    snap = velocity_snapshot(g.world, seed, snap_group, threshold=g.detector.threshold)
    snap["group"] = snap_group
    measured = {g.index: _MEASURED[k] for g in groups if (k := _plume_key(spec, g, seed)) in _MEASURED}
    report.write_experiment_outputs(
        e.store.out,
        spec,
        groups,
        e.cfg,
        snap,
        wall_time_s=time.monotonic() - t0,
        compute_s=e.store.compute_s(),
        paths=e.store.sample_paths(),
        virtual_plumes=_virtual_plumes(spec, groups, seed, measured),
    )


# Virtual-plume summaries measured by this process's runs, by what they depend on.
_MEASURED: dict[tuple, dict] = {}


def forget_measurements() -> None:
    """Forget the virtual plumes this process has measured (a benchmark times them anew)."""
    from plume_pilot.experiment import start

    _MEASURED.clear()
    start.measure_start_plume.cache_clear()


def _plume_key(spec: ExperimentSpec, g: Group, seed: int) -> tuple:
    return (g.world, g.detector.filled_threshold, seed, spec.start.x_min_m, spec.start.x_max_m)


def _virtual_plumes(
    spec: ExperimentSpec, groups: list[Group], seed: int, measured: dict[int, dict]
) -> dict[int, dict | None]:
    """Each group's virtual-plume summary: as its batches measured it, else (batches of an
    earlier invocation, resumed) measured here."""
    if not spec.start.uses_virtual_plume:
        return {g.index: None for g in groups}
    missing = [g for g in groups if g.index not in measured]
    here = {g: vp.summary() for g, vp in start_plumes(spec, missing, seed).items()}
    return {g.index: measured.get(g.index, here.get(g.index)) for g in groups}


def _snapshot_group(groups: list[Group]) -> int:
    """Group for Fig. 2: the one closest to the shared defaults (TI 0.15 in the TI sweep)."""
    default = WorldConfig()
    for g in groups:
        if g.world == default:
            return g.index
    return groups[len(groups) // 2].index
