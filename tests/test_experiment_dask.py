"""Experiments on a real Dask cluster: a ``dask scheduler`` and a ``dask worker`` (two worker
processes) started here on free loopback ports and stopped here. The outputs must be the same
bytes as a local run's, also when a worker dies mid-batch and after ``--resume``."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import dask_cluster
import pytest

distributed = pytest.importorskip("distributed")
from plume_pilot.cli import main  # noqa: E402
from plume_pilot.experiment import load_spec, run_experiment  # noqa: E402
from plume_pilot.running.dask_backend import DaskBackend  # noqa: E402

SMALL = """\
name: small
sweep:
  wind.turbulence_intensity: [0.10, 0.30]
n_fields: 3
fliers_per_field: 10
radii_m: [0.15, 0.25]
start: {x_min_m: 6.0, x_max_m: 12.0, y_half_width_m: 1.5}
time_limit_s: 30.0
fields_per_batch: 1
seed: 7
"""


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``tcp://127.0.0.1:PORT`` of a scheduler with two single-threaded workers."""
    # The test's own task wrapper (_die_once) is pickled by reference: they import it.
    with dask_cluster.cluster(tmp_path_factory.mktemp("dask"), workers=2) as addr:
        yield addr


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("local")
    (d / "small.yaml").write_text(SMALL)
    spec, groups = load_spec(d / "small.yaml")
    return run_experiment(spec, groups, d / "out", workers=1)


def _files(d: Path) -> dict[str, bytes]:
    return {n: (d / n).read_bytes() for n in ("flights.csv", "table1.csv")}


def test_cli_scheduler_gives_the_local_bytes(cluster: str, local_run: Path, tmp_path: Path) -> None:
    f = tmp_path / "small.yaml"
    f.write_text(SMALL)
    assert main(["experiment", str(f), "--out", str(tmp_path / "d"), "--scheduler", cluster]) == 0
    assert _files(tmp_path / "d") == _files(local_run)


def _die_once(marker: str, victim: int, fn, *args, on_progress):
    """Run ``fn``; but the first time batch ``victim`` arrives, kill this worker process."""
    batch = args[2]
    if batch.index == victim and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)  # the worker dies mid-task, as a killed machine would
    return fn(*args, on_progress=on_progress)


class _DyingBackend(DaskBackend):
    def __init__(self, address: str, marker: Path, victim: int) -> None:
        super().__init__(address)
        self.marker, self.victim = marker, victim

    def run_jobs(self, jobs, on_result, on_progress, interrupts) -> None:
        import dataclasses
        import functools

        # Only the batches (not the virtual-plume measurements) are wrapped.
        jobs = [
            dataclasses.replace(j, fn=functools.partial(_die_once, str(self.marker), self.victim, j.fn))
            if j.key[0] == "batch"
            else j
            for j in jobs
        ]
        super().run_jobs(jobs, on_result, on_progress, interrupts)


def test_a_lost_worker_costs_only_its_batch(cluster: str, local_run: Path, tmp_path: Path) -> None:
    (tmp_path / "small.yaml").write_text(SMALL)
    spec, groups = load_spec(tmp_path / "small.yaml")
    marker = tmp_path / "died"
    with _DyingBackend(cluster, marker, victim=3) as b:
        run_experiment(spec, groups, tmp_path / "d", backend=b)
        # The worker did die, and the scheduler ran the batch again elsewhere.
        assert marker.exists()
        deadline = time.monotonic() + dask_cluster.START_TIMEOUT_S
        b.client.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
    assert _files(tmp_path / "d") == _files(local_run)


def test_resume_on_the_cluster_or_locally(cluster: str, local_run: Path, tmp_path: Path) -> None:
    (tmp_path / "small.yaml").write_text(SMALL)
    spec, groups = load_spec(tmp_path / "small.yaml")
    with DaskBackend(cluster) as b:
        run_experiment(spec, groups, tmp_path / "a", backend=b, stop_after_batches=2)
        assert not (tmp_path / "a" / "table1.csv").exists()
        run_experiment(spec, groups, tmp_path / "a", backend=b, resume=True)
        # Started locally, completed on the cluster.
        run_experiment(spec, groups, tmp_path / "b", workers=1, stop_after_batches=3)
        run_experiment(spec, groups, tmp_path / "b", backend=b, resume=True)
    assert _files(tmp_path / "a") == _files(local_run)
    assert _files(tmp_path / "b") == _files(local_run)


def test_unreachable_scheduler_is_an_error_naming_it(tmp_path: Path, capsys) -> None:
    f = tmp_path / "small.yaml"
    f.write_text(SMALL)
    addr = f"tcp://127.0.0.1:{dask_cluster.free_port()}"
    argv = ["experiment", str(f), "--out", str(tmp_path / "d"), "--scheduler", addr]
    assert main(argv) == 2
    assert addr in capsys.readouterr().err
