"""``DaskBackend.run_jobs`` without a cluster (a recording client): a job reaches the
scheduler only once the jobs it depends on are stored here, with their results as values,
so the scheduler never pins it to the worker holding a dependency."""

from __future__ import annotations

from typing import Any

from plume_pilot.running.dask_backend import DaskBackend
from plume_pilot.running.workers import Dep, Interrupts, Job


class _Future:
    def __init__(self, value: Any) -> None:
        self.status = "finished"
        self._value = value

    def add_done_callback(self, cb: Any) -> None:
        cb(self)

    def result(self) -> Any:
        return self._value

    def release(self) -> None:
        pass


class _Client:
    def __init__(self, log: list) -> None:
        self.log = log

    def submit(self, fn: Any, *args: Any, key: str, pure: bool, priority: int) -> _Future:
        self.log.append(("submit", key.rsplit("-", 1)[1], args[1]))
        return _Future(fn(*args))

    def cancel(self, futures: list) -> None:
        pass


def _double(x: int, on_progress: Any) -> int:
    on_progress(1)
    return 2 * x


def test_dependent_jobs_are_submitted_after_their_dependencies_are_stored_with_values() -> None:
    log: list = []
    backend = DaskBackend("tcp://127.0.0.1:1")
    backend._client = _Client(log)
    jobs = [Job("m", _double, (5,)), Job("b0", _double, (Dep("m"),)), Job("b1", _double, (Dep("b0"),))]
    stored: list = []

    def on_result(job: Job, res: Any) -> None:
        log.append(("stored", job.key, res))
        stored.append(res)

    n = []
    backend.run_jobs(jobs, on_result, n.append, Interrupts())
    assert log == [
        ("submit", "0", [5]),
        ("stored", "m", 10),
        ("submit", "1", [10]),
        ("stored", "b0", 20),
        ("submit", "2", [20]),
        ("stored", "b1", 40),
    ]
    assert sum(n) == 3


def _add(a: int, b: int, on_progress: Any) -> int:
    return a + b


def test_a_job_with_two_dependencies_is_submitted_once_after_both() -> None:
    log: list = []
    backend = DaskBackend("tcp://127.0.0.1:1")
    backend._client = _Client(log)
    jobs = [
        Job("m1", _double, (1,)),
        Job("m2", _double, (2,)),
        Job("b", _add, (Dep("m1"), Dep("m2"))),
        Job("c", _double, (3,)),
    ]
    got: dict = {}
    backend.run_jobs(jobs, lambda job, res: got.update({job.key: res}), lambda n: None, Interrupts())
    submits = [e for e in log if e[0] == "submit"]
    # The independent jobs go at once, in order; "b" once, with both values.
    assert submits == [
        ("submit", "0", [1]),
        ("submit", "1", [2]),
        ("submit", "3", [3]),
        ("submit", "2", [2, 4]),
    ]
    assert got == {"m1": 2, "m2": 4, "b": 6, "c": 6}
