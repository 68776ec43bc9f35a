"""Dask scaling: one experiment of ~20,000 flights on a local Dask cluster of 1 and then 2
single-threaded worker processes (``distributed.LocalCluster``), through the same
``DaskBackend`` as ``plume-pilot experiment --scheduler``.

Timed: ``run_experiment`` with the report left out (``make_report=False``: figures are drawn
by the submitting process, whatever the cluster), after the workers are up and have loaded
the compiled kernels. The two runs' ``flights.csv`` must be the same bytes.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from plume_pilot.experiment import ExperimentSpec, Progress, resolve_groups, run_experiment
from plume_pilot.experiment.dask_backend import DaskBackend


def scaling_spec(n_flights: int = 20_000, time_limit_s: float = 120.0) -> ExperimentSpec:
    """Four TI levels x 10 fields, fliers per field to make ``n_flights``; 5 fields a batch
    (8 batches: enough to keep 2 workers busy, few enough that each is a real batch)."""
    tis = [0.10, 0.15, 0.20, 0.25]
    per_field = max(1, n_flights // (len(tis) * 10))
    return ExperimentSpec(
        name="dask_scaling",
        sweep={"wind.turbulence_intensity": tis},
        n_fields=10,
        fliers_per_field=per_field,
        fields_per_batch=5,
        time_limit_s=time_limit_s,
        sample_paths=0,
    )


def bench_dask(
    n_flights: int = 20_000, workers: tuple[int, ...] = (1, 2), time_limit_s: float = 120.0
) -> dict[str, Any]:
    try:
        from distributed import LocalCluster
    except ImportError:
        return {"skipped": "distributed is not installed (pip install 'plume-pilot[dask]')"}
    from plume_pilot.experiment import warm
    from plume_pilot.experiment.runner import forget_measurements
    from sim import kernels

    spec = scaling_spec(n_flights, time_limit_s)
    groups = resolve_groups(spec)
    n = len(groups) * spec.n_fields * spec.fliers_per_field
    res: dict[str, Any] = {"flights": n, "batches": len(groups) * 2}
    walls = {}
    csvs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in workers:
            with (
                LocalCluster(
                    n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None
                ) as cluster,
                DaskBackend(cluster.scheduler_address) as backend,
            ):
                backend.client.wait_for_workers(w)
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
                walls[w] = time.perf_counter() - tic
                cpu1 = backend.client.run(time.process_time)
                # Cores the workers actually got: on a shared machine, fewer than asked.
                busy = sum(cpu1[k] - cpu0[k] for k in cpu1 if k in cpu0) / walls[w]
                csvs[w] = (out / "flights.csv").read_bytes()
            res[f"wall time, {w} Dask worker(s) (s)"] = walls[w]
            res[f"worker cores busy on average, {w} worker(s)"] = busy
    if len(walls) > 1:
        lo, hi = min(walls), max(walls)
        res[f"speed-up, {hi} vs {lo} workers"] = walls[lo] / walls[hi]
        res["same flights.csv bytes"] = len(set(csvs.values())) == 1
    return res
