"""Dask scaling: one experiment of ~20,000 flights on a local Dask cluster of 1 and then 2
single-threaded worker processes (``distributed.LocalCluster``), through the same
``DaskBackend`` as ``plume-pilot experiment --scheduler``; and a campaign of full-loop SITL
flights the same way, as ``plume-pilot campaign --scheduler`` flies it
(:func:`bench_campaign_dask`).

The cluster runs with Dask's monitors slowed (:data:`QUIET_DASK`). Timed: ``run_experiment``
with the report left out (``make_report=False``: figures are drawn by the submitting process,
whatever the cluster), after the workers are up and have loaded the compiled kernels. The two
runs' ``flights.csv`` must be the same bytes.
"""

from __future__ import annotations

import importlib.util
import itertools
import shutil
import statistics
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from plume_pilot.experiment import ExperimentSpec, resolve_groups, run_experiment
from plume_pilot.experiment.spec import make_batches
from plume_pilot.running.dask_backend import DaskBackend
from plume_pilot.running.progress import Progress

# Dask's own monitors, slowed or off for a compute-bound sweep: the statistical profiler
# (a stack sample every 10 ms), the event-loop tick (20 ms), the memory and system monitors,
# and work stealing (batches are queued on the scheduler and handed out as workers free up).
# With the defaults a lone worker used 1.04 cores and the submitting process 0.5-0.9 s CPU
# a run; with these, 1.00 and 0.34-0.46 s (four pairs in turn). README: the same settings
# for a cluster.
QUIET_DASK = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "200ms",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.scheduler.work-stealing": False,
}


# A campaign's tasks are few and long (seconds each): a single-threaded worker is given one
# at a time (Dask's default 1.1 gives it two, and with work stealing off the last flights
# could wait behind a busy worker while the other sat idle).
CAMPAIGN_DASK = {**QUIET_DASK, "distributed.scheduler.worker-saturation": 1.0}


def scaling_spec(n_flights: int = 20_000, time_limit_s: float = 120.0) -> ExperimentSpec:
    """Four TI levels x 10 fields, fliers per field to make ``n_flights``; 2 fields a batch.
    20 batches: with 8 (5 fields a batch) the batches' unequal costs left one worker idle at
    the end (2 vs 1 workers 1.38-1.90x over five quiet pairs, against 1.73-1.97x)."""
    tis = [0.10, 0.15, 0.20, 0.25]
    per_field = max(1, n_flights // (len(tis) * 10))
    return ExperimentSpec(
        name="dask_scaling",
        sweep={"wind.turbulence_intensity": tis},
        n_fields=10,
        fliers_per_field=per_field,
        fields_per_batch=2,
        time_limit_s=time_limit_s,
        sample_paths=0,
    )


def bench_dask(
    n_flights: int = 20_000,
    workers: tuple[int, ...] = (1, 2),
    time_limit_s: float = 120.0,
    repeats: int = 3,
) -> dict[str, Any]:
    """Each worker count ``repeats`` times, in turn (1, 2, 1, 2, ...) so that a change of
    the machine's load falls on both; medians, and the median of the pairs' ratios."""
    if importlib.util.find_spec("distributed") is None:
        return {"skipped": "distributed is not installed (pip install 'plume-pilot[dask]')"}
    from plume_pilot.experiment import warm
    from plume_pilot.experiment.run import forget_measurements
    from sim import kernels

    spec = scaling_spec(n_flights, time_limit_s)
    groups = resolve_groups(spec)
    n = len(groups) * spec.n_fields * spec.fliers_per_field
    res: dict[str, Any] = {"flights": n, "batches": len(make_batches(spec, groups)), "repeats": repeats}
    walls: dict[int, list[float]] = {w: [] for w in workers}
    busys: dict[int, list[float]] = {w: [] for w in workers}
    csvs = set()
    with tempfile.TemporaryDirectory() as tmp:
        for _, w in itertools.product(range(repeats), workers):
            with _local_backend(w, QUIET_DASK) as backend:
                backend.client.run(kernels.warm_up)
                backend.client.run(warm.warm_up)
                out = Path(tmp) / f"w{w}"
                forget_measurements()  # both runs measure their worlds
                cpu0 = backend.client.run(time.process_time)
                tic = time.perf_counter()
                run_experiment(
                    spec,
                    groups,
                    out,
                    backend=backend,
                    progress=Progress(2 * n, min_interval_s=60.0),
                    make_report=False,
                )
                wall = time.perf_counter() - tic
                cpu1 = backend.client.run(time.process_time)
                # Cores the workers actually got: on a shared machine, fewer than asked.
                busys[w].append(sum(cpu1[k] - cpu0[k] for k in cpu1 if k in cpu0) / wall)
                walls[w].append(wall)
                csvs.add((out / "flights.csv").read_bytes())
                shutil.rmtree(out)
    for w in workers:
        res[f"wall time, {w} Dask worker(s), median (s)"] = statistics.median(walls[w])
        res[f"worker cores busy on average, {w} worker(s)"] = statistics.median(busys[w])
    if len(workers) > 1:
        res.update(_pair_speedups(walls, workers))
        res["same flights.csv bytes"] = len(csvs) == 1
    return res


def bench_campaign_dask(
    campaign_file: str = "campaign/demo.yaml",
    n_flights: int = 20,
    workers: tuple[int, ...] = (1, 2),
    repeats: int = 3,
) -> dict[str, Any]:
    """The campaign (lockstep, its ideal and baseline flights included) on a local Dask
    cluster of each worker count, ``repeats`` times in turn as :func:`bench_dask`. Timed:
    ``run_campaign`` without the report, after the workers are up and have imported the
    project. The runs' flights.csv, wall-clock columns aside, must be the same."""
    if importlib.util.find_spec("distributed") is None:
        return {"skipped": "distributed is not installed (pip install 'plume-pilot[dask]')"}
    import csv
    import io

    from plume_common import resources
    from plume_pilot.campaign import load_campaign
    from plume_pilot.campaign.run import run_campaign

    campaign = load_campaign(resources.resolve(campaign_file), flights=n_flights)
    res: dict[str, Any] = {"campaign": f"{campaign_file}, {campaign.n_flights} flights", "repeats": repeats}
    walls: dict[int, list[float]] = {w: [] for w in workers}
    busys: dict[int, list[float]] = {w: [] for w in workers}
    tables = set()
    with tempfile.TemporaryDirectory() as tmp:
        for _, w in itertools.product(range(repeats), workers):
            with _local_backend(w, CAMPAIGN_DASK) as backend:
                backend.client.run(_import_campaign)
                out = Path(tmp) / f"w{w}"
                cpu0 = backend.client.run(_cpu_s)
                tic = time.perf_counter()
                run_campaign(campaign, out, backend=backend, stream=io.StringIO(), make_report=False)
                wall = time.perf_counter() - tic
                cpu1 = backend.client.run(_cpu_s)
                # Cores the workers and their flights (child, SITL) got: on a shared machine,
                # fewer than asked.
                busys[w].append(sum(cpu1[k] - cpu0[k] for k in cpu1 if k in cpu0) / wall)
                walls[w].append(wall)
                rows = csv.DictReader((out / "flights.csv").open())
                tables.add(tuple(tuple((k, v) for k, v in r.items() if k != "wall_s") for r in rows))
                shutil.rmtree(out)
    for w in workers:
        res[f"wall time, {w} Dask worker(s), median (s)"] = statistics.median(walls[w])
        res[f"wall time per flight, {w} worker(s), median (s)"] = (
            statistics.median(walls[w]) / campaign.n_flights
        )
        res[f"cores busy on average, {w} worker(s) and their flights"] = statistics.median(busys[w])
    if len(workers) > 1:
        res.update(_pair_speedups(walls, workers))
        res["same flights.csv but wall_s"] = len(tables) == 1
    return res


def _cpu_s() -> float:
    """CPU seconds of this worker and of its reaped children (the flights and their SITLs)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _import_campaign() -> None:
    import plume_pilot.campaign.dask  # noqa: F401 - what every flight task unpickles


@contextmanager
def _local_backend(n_workers: int, config: dict) -> Iterator[DaskBackend]:
    """A local cluster of ``n_workers`` single-threaded worker processes under ``config``,
    all up, and the backend on it."""
    import dask
    from distributed import LocalCluster

    with (
        dask.config.set(config),
        LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        DaskBackend(cluster.scheduler_address) as backend,
    ):
        backend.client.wait_for_workers(n_workers)
        yield backend


def _pair_speedups(walls: dict[int, list[float]], workers: tuple[int, ...]) -> dict[str, Any]:
    """The fewest workers' wall times over the most's, run by run (the runs alternate)."""
    lo, hi = min(workers), max(workers)
    ratios = [a / b for a, b in zip(walls[lo], walls[hi], strict=True)]
    return {
        f"speed-up, {hi} vs {lo} workers, median of pairs": statistics.median(ratios),
        "speed-up of each pair": ", ".join(f"{r:.2f}" for r in ratios),
    }
