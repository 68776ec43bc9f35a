"""Running an experiment: its batches (``plume_pilot.experiment.batch``) in worker
processes or on a Dask cluster, with progress, into the results store
(``plume_pilot.experiment.store``); the Fig. 2 snapshot.

Reproducibility: field ``f`` of group ``g`` draws everything (wind/plume, start positions,
flier seeds) from ``SeedSequence(seed, spawn_key=(g, f))``, and no draw depends on which
other fields share its batch or process, so results are bit-identical for any ``workers``
and any batching. Batches (fixed slices of a group's fields) are stored as they finish;
``resume`` runs only the missing batches and rebuilds the outputs.
"""

from __future__ import annotations

import math
import os
import sys
import time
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
from plume_pilot.experiment.start import start_plumes
from plume_pilot.experiment.store import Store
from plume_pilot.experiment.workers import ExperimentInterrupted, Interrupts, run_in_workers
from sim.config import WorldConfig
from sim.plume import reference_threshold

__all__ = ["FieldWorld", "Progress", "advance", "baseline_navigator", "build_fields", "run_batch"]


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
    thr = reference_threshold(world.plume) if threshold is None else threshold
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


# -- progress ----------------------------------------------------------------------------------
class Progress:
    """flights done / total, rate and ETA: a redrawn bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, stream: Any = None, min_interval_s: float = 2.0) -> None:
        self.total, self.done = total, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.base = 0
        self.min_interval_s = min_interval_s
        self._last = -1e9

    def start(self, already: int) -> None:
        self.done = self.base = already
        self.t0 = time.monotonic()
        self.update(0, force=True)

    def update(self, n: int, force: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if not (force or self.tty or now - self._last >= self.min_interval_s or self.done >= self.total):
            return
        self._last = now
        el = now - self.t0
        rate = (self.done - self.base) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        eta_s = f"{eta:5.0f}s" if math.isfinite(eta) else "    ?"
        msg = f"{self.done}/{self.total} flights  {rate:7.1f} flights/s  ETA {eta_s}"
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {msg}")
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()


# -- an experiment -----------------------------------------------------------------------------
def _run_batch_task(
    spec: ExperimentSpec, group: Group, batch: Batch, seed: int, widths: Any, on_progress: Any
) -> dict:
    """A worker's task (module level, so a spawned worker can import it)."""
    return run_batch(spec, group, batch, seed, on_progress=on_progress, start_half_width=widths)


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
    :class:`~plume_pilot.experiment.workers.ExperimentInterrupted` (a ``KeyboardInterrupt``)
    is raised; ``resume`` then completes the run to the same bytes.

    ``stop_after_batches`` ends the run after that many new batches (as an interruption
    would), leaving a resumable directory; used by the tests.

    ``backend``: where batches run instead of the local process pool, an object with
    ``run(fn, tasks, on_result, on_progress, interrupts)`` such as
    :class:`~plume_pilot.experiment.dask_backend.DaskBackend`; ``workers`` is then unused.
    """
    t0 = time.monotonic()
    seed = spec.seed if seed is None else seed
    cfg = resolved_config(spec, groups, seed)
    batches = make_batches(spec, groups)
    store = Store(out_dir, spec, groups, batches)
    with Interrupts() as interrupts:
        store.open(cfg, seed, resume)
        try:
            done = store.finished()
            todo = [b for b in batches if b.index not in done]
            # Every batch flies the strategy and the straight-upwind baseline.
            n_of = {b.index: 2 * len(b.fields) * spec.fliers_per_field for b in batches}
            # The start region's width is measured by the batches themselves, once per world
            # and worker (experiment.start), so distinct worlds are measured in parallel.
            # Worlds measured by earlier runs of this process are not measured again.
            plume_summaries = {
                g.index: _MEASURED[k] for g in groups if (k := _plume_key(spec, g, seed)) in _MEASURED
            }

            def keep(res: dict) -> None:
                if res.get("virtual_plume") is not None:
                    g = groups[batches[res["batch"]].group]
                    plume_summaries[g.index] = _MEASURED[_plume_key(spec, g, seed)] = res["virtual_plume"]
                store.add(res)

            def widths(g: int) -> tuple[np.ndarray, np.ndarray] | None:
                vp = plume_summaries.get(g)
                return None if vp is None else (np.array(vp["x_m"]), np.array(vp["half_width_m"]))

            prog = progress or Progress(sum(n_of.values()))
            prog.start(sum(n_of[i] for i in done))
            if workers is None:
                workers = os.cpu_count() or 1
            workers = max(1, min(workers, len(todo) or 1))
            if stop_after_batches is not None:
                todo = todo[:stop_after_batches]
            tasks = [(spec, groups[b.group], b, seed, widths(b.group)) for b in todo]
            if backend is not None:
                backend.run(_run_batch_task, tasks, keep, prog.update, interrupts)
            elif workers == 1:
                for b in todo:
                    res = run_batch(
                        spec,
                        groups[b.group],
                        b,
                        seed,
                        on_progress=prog.update,
                        start_half_width=widths(b.group),
                    )
                    with interrupts.deferred():
                        keep(res)
            else:
                # Forked workers inherit the compiled batch loop instead of each loading it.
                warm.warm_up()
                run_in_workers(_run_batch_task, tasks, workers, keep, prog.update, interrupts)
        except ExperimentInterrupted as e:
            raise ExperimentInterrupted(
                e.signum,
                f"{e}: {len(store.finished())} of {len(batches)} batches kept in {store.out}; "
                "resume to complete the run",
            ) from None
        finally:
            with interrupts.held():
                store.close()
    if store.complete():
        store.assemble()
        if make_report:
            snap_group = _snapshot_group(groups)
            g = groups[snap_group]
            snap = velocity_snapshot(g.world, seed, snap_group, threshold=g.detector.threshold)
            snap["group"] = snap_group
            report.write_experiment_outputs(
                store.out,
                spec,
                groups,
                cfg,
                snap,
                wall_time_s=time.monotonic() - t0,
                compute_s=store.compute_s(),
                paths=store.sample_paths(),
                virtual_plumes=_virtual_plumes(spec, groups, seed, plume_summaries),
            )
    return store.out


# Virtual-plume summaries measured by this process's runs, by what they depend on.
_MEASURED: dict[tuple, dict] = {}


def forget_measurements() -> None:
    """Forget the virtual plumes this process has measured (a benchmark times them anew)."""
    from plume_pilot.experiment import start

    _MEASURED.clear()
    start.measure_start_plume.cache_clear()


def _plume_key(spec: ExperimentSpec, g: Group, seed: int) -> tuple:
    return (g.world, float(g.detector.threshold), seed, spec.start.x_min_m, spec.start.x_max_m)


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
