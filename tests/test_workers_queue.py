"""The local pool's queue (``running.workers.run_jobs_in_workers``): jobs whose
dependencies are met are queued in list order without waiting for the parent, so a parent
busy with one result (writing a report) never leaves the workers idle."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from plume_pilot.running.workers import Dep, Interrupts, Job, run_jobs_in_workers

_TIMEOUT_S = 60.0


def _touch(path: str, on_progress: Any) -> str:
    Path(path).write_text("done")
    return path


def test_workers_go_on_while_the_parent_is_busy_with_a_result(tmp_path: Path) -> None:
    paths = [str(tmp_path / f"job{i}") for i in range(8)]
    jobs = [Job(i, _touch, (p,)) for i, p in enumerate(paths)]
    seen_all: list[bool] = []

    def on_result(job: Job, res: Any) -> None:
        if not seen_all:
            # While the parent is held here, the one worker must still get every other job.
            deadline = time.monotonic() + _TIMEOUT_S
            while not all(Path(p).exists() for p in paths) and time.monotonic() < deadline:
                time.sleep(0.01)
            seen_all.append(all(Path(p).exists() for p in paths))

    run_jobs_in_workers(jobs, 1, on_result, lambda n: None, Interrupts())
    assert seen_all == [True]


def _value(x: int, on_progress: Any) -> int:
    return x


def test_jobs_run_in_list_order_as_their_dependencies_are_met(tmp_path: Path) -> None:
    # One worker runs the queue in order: the job waiting for "a" does not hold back "c" and
    # "d" (queued past it to keep the worker busy), and runs as soon as "a" is in.
    jobs = [
        Job("a", _value, (1,)),
        Job("b", _value, (Dep("a"),)),
        Job("c", _value, (3,)),
        Job("d", _value, (4,)),
    ]
    order: list = []
    run_jobs_in_workers(jobs, 1, lambda job, res: order.append((job.key, res)), lambda n: None, Interrupts())
    assert order == [("a", 1), ("c", 3), ("b", 1), ("d", 4)]
