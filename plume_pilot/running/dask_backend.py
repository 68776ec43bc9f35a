"""A run's tasks on a Dask distributed cluster, for sweeps that outgrow one machine: an
experiment's batches here, a campaign's flights through ``plume_pilot.campaign.dask``.

``plume-pilot experiment FILE --scheduler tcp://HOST:8786`` submits every batch of the run
to the cluster's scheduler as one task; the results come back to this process, which stores
them exactly as the local pool's (``plume_pilot.experiment.store``), so the outputs are the
same bytes whichever backend ran them and however many workers there were: a batch's
result depends only on its seed and fields (``plume_pilot.experiment.run``), and
``flights.csv`` is assembled in batch order.

Failures: a worker lost mid-run (killed, its machine gone) loses only the batches it was
running; the scheduler runs them again on another worker (up to Dask's
``distributed.scheduler.allowed-failures``, then the run fails naming the batch). A
batch that raises fails the run with the worker's traceback. An interruption here (SIGINT,
SIGTERM) cancels what is still queued or running and keeps every batch already stored, so
``--resume`` completes the run, on the cluster or locally.

Workers import ``plume_pilot`` themselves: install the project (``pip install
'plume-pilot[dask]'``) in the environment that runs ``dask worker``.
"""

from __future__ import annotations

import queue
import uuid
from collections.abc import Callable
from typing import Any

from plume_pilot.running.workers import Interrupts, Job

# How often this process looks for finished batches (and so for an interruption), s.
_POLL_S = 0.2


def _task(fn: Callable[..., Any], args: list) -> tuple[Any, int]:
    """On a worker: the batch, and the flights it reported (progress is told on arrival)."""
    n = [0]

    def count(k: int) -> None:
        n[0] += k

    return fn(*args, on_progress=count), n[0]


def _traceback(fut: Any) -> str:
    import traceback

    try:
        return "".join(traceback.format_tb(fut.traceback()))
    except Exception:  # noqa: BLE001 - a missing traceback must not hide the failure
        return ""


def check_address(address: str) -> None:
    """ValueError unless ``address`` parses as a scheduler's (``tcp://HOST:PORT``). Checked
    before connecting: a ``Client`` that fails to parse its address is left half-built, and
    its finaliser then waits 20 s and prints a traceback at exit."""
    from distributed.comm import get_address_host_port

    try:
        _, port = get_address_host_port(address)
    except ValueError as e:
        raise ValueError(f"not a scheduler address such as tcp://HOST:8786 ({e})") from None
    if not 0 < port < 65536:
        raise ValueError(f"not a scheduler address such as tcp://HOST:8786 (port {port})")


class DaskBackend:
    """Runs tasks on the Dask scheduler at ``address`` (``tcp://HOST:PORT``).

    Connects on first use and stays connected until :meth:`close` (or the end of a
    ``with`` block), so several experiment files share one connection.
    """

    def __init__(self, address: str, connect_timeout_s: float = 10.0) -> None:
        if not address:
            raise ValueError("address: must be a scheduler address such as tcp://HOST:8786")
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self._client: Any = None

    def __enter__(self) -> DaskBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client(self) -> Any:
        if self._client is None:
            try:
                from distributed import Client
            except ImportError as e:  # pragma: no cover - depends on the install
                raise RuntimeError("--scheduler needs the dask extra: pip install 'plume-pilot[dask]'") from e
            check_address(self.address)
            self._client = Client(self.address, timeout=self.connect_timeout_s, set_as_default=False)
        return self._client

    def n_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def run(
        self,
        fn: Callable[..., Any],
        tasks: list[tuple],
        on_result: Callable[[Any], None],
        on_progress: Callable[[int], None],
        interrupts: Interrupts,
        what: str = "batch",
    ) -> None:
        """``fn(*task, on_progress=...)`` for every task on the cluster; the same contract as
        :func:`plume_pilot.running.workers.run_in_workers` (``on_result`` inside
        ``interrupts.deferred()``; a failing task raises ``RuntimeError`` naming the ``what``
        and its index)."""
        jobs = [Job(i, fn, tuple(t)) for i, t in enumerate(tasks)]
        self.run_jobs(jobs, lambda job, res: on_result(res), on_progress, interrupts, what=what)

    def run_jobs(
        self,
        jobs: list[Job],
        on_result: Callable[[Job, Any], None],
        on_progress: Callable[[int], None],
        interrupts: Interrupts,
        what: str = "batch",
    ) -> None:
        """Every job on the cluster, as :func:`~plume_pilot.running.workers.run_jobs_in_workers`:
        a job is submitted once the jobs its :class:`~plume_pilot.running.workers.Dep`
        arguments name are stored here, with their results as values; earlier jobs first
        (priority).

        Not as futures: the scheduler places a task that depends on another's result on the
        worker holding it, so every batch of a world would run where its measurement ran
        (work stealing did not move them: 4.5 vs 4.0 s busy on two workers, one idle at the
        end). Tasks without dependencies are handed to workers as they free up."""
        if not jobs:
            return
        sub = _Submitter(self.client, jobs)
        try:
            sub.submit([i for i in range(len(jobs)) if sub.missing[i] == 0])
            left = len(jobs)
            while left:
                try:
                    i = sub.arrived.get(timeout=_POLL_S)
                except queue.Empty:
                    continue
                res, n = sub.collect(i, what)
                left -= 1
                on_progress(n)
                with interrupts.deferred():
                    on_result(jobs[i], res)
                sub.stored(i, res)
        finally:
            with interrupts.held():
                sub.cancel()


class _Submitter:
    """A run's jobs on the cluster: each submitted once the jobs it depends on are stored
    here (their results its arguments), earlier jobs first (priority)."""

    def __init__(self, client: Any, jobs: list[Job]) -> None:
        self.client = client
        self.jobs = jobs
        self.run_id = uuid.uuid4().hex[:12]
        self.arrived: queue.Queue = queue.Queue()
        self.futures: dict[int, Any] = {}
        self.results: dict[Any, Any] = {}  # of the jobs others depend on
        # Per job, its dependencies not yet stored; per key, the jobs waiting for it.
        self.missing = [len(set(j.deps)) for j in jobs]
        self.dependents: dict[Any, list[int]] = {}
        for i, j in enumerate(jobs):
            for d in set(j.deps):
                self.dependents.setdefault(d, []).append(i)

    def submit(self, ready: list[int]) -> None:
        for i in ready:
            job = self.jobs[i]
            fut = self.client.submit(
                _task,
                job.fn,
                list(job.resolved(self.results)),
                key=f"plume-pilot-{self.run_id}-{i}",
                pure=False,
                priority=-i,
            )
            fut.add_done_callback(lambda f, i=i: self.arrived.put(i))
            self.futures[i] = fut

    def collect(self, i: int, what: str) -> tuple[Any, int]:
        """Job ``i``'s result and progress count (its future released); a failure raises."""
        fut = self.futures.pop(i)
        if fut.status != "finished":
            exc = fut.exception() if fut.status == "error" else None
            raise RuntimeError(
                f"{what} task {i} {fut.status} on the Dask cluster: {exc!r}\n{_traceback(fut)}"
            ) from exc
        res, n = fut.result()
        fut.release()
        return res, n

    def stored(self, i: int, res: Any) -> None:
        """Job ``i``'s result kept for the jobs that depend on it; those now ready go."""
        key = self.jobs[i].key
        if key in self.dependents:
            self.results[key] = res
            for k in self.dependents[key]:
                self.missing[k] -= 1
            self.submit([k for k in self.dependents[key] if self.missing[k] == 0])

    def cancel(self) -> None:
        if self.futures:
            self.client.cancel(list(self.futures.values()))
        self.futures.clear()
