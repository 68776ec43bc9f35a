"""Campaign flights on a Dask cluster: ``plume-pilot campaign FILE --scheduler tcp://HOST:8786``.

Each flight is one task on the cluster, submitted through the runs' Dask backend
(:class:`~plume_pilot.running.dask_backend.DaskBackend`: one connection, tasks handed out
in flight order, a failing task fails the run naming it, a lost worker's flight flown again
on another). On the worker the task flies the flight in a child process (a fresh
interpreter started with ``subprocess.Popen``) in a temporary directory, and returns the
flight's record with its log directory packed (tar.gz); this process unpacks the logs into
``DIR/flights/fNNNN/`` and then keeps the record, as a local run does. So the results
directory is the same whatever machine flew a flight, and the worker needs no shared
filesystem.

Why a child process: a Dask worker runs tasks in threads of a daemonic process, where a flight
could neither install its SIGTERM handler (signals are the main thread's) nor be stopped
(a thread cannot be killed), and flights in threads of one worker (``dask worker`` defaults
to a thread per core) would share one interpreter lock. The child is killed by the kernel if
the worker dies (PR_SET_PDEATHSIG), and its SITL subprocess with it (see
``plume_pilot.campaign.flights``). A child costs an interpreter start and the imports
(about 0.5 s of CPU) per flight.

Interruption: the backend cancels the futures still queued or running and this module sets
the run's stop event (a ``distributed.Event``): every task still flying kills its child (whose
SIGTERM handler kills the SITL first) within :data:`_STOP_POLL_S` and ends, so the workers
are free at once for ``--resume``.

Workers import ``plume_pilot`` themselves: install the project (``pip install
'plume-pilot[dask]'``) in the environment that runs ``dask worker``.
"""

from __future__ import annotations

import io
import pickle
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from plume_pilot.running.dask_backend import DaskBackend
from plume_pilot.running.workers import Interrupts

# How often a task looks at its child (a flight's end is seen this late at most), s.
_WAIT_S = 0.05
# How often a task asks the scheduler whether the run was stopped: one request per running
# flight at this interval, s.
_STOP_POLL_S = 1.0
# How long a stopped child gets to kill its SITL and exit before it is killed, s.
_STOP_GRACE_S = 5.0
# The child's log kept for the error when a flight fails, characters.
_LOG_TAIL = 4000
_CHILD = "import sys\nfrom plume_pilot.campaign.dask import child_main\nsys.exit(child_main(sys.argv[1]))\n"


class FlightStopped(RuntimeError):
    """A flight ended on its worker because the campaign was interrupted."""


def child_main(work_dir: str) -> int:
    """In the child process: ``fn(*args)`` from ``work_dir/task.pkl``, its result into
    ``work_dir/result.pkl`` (renamed into place when whole)."""
    from plume_pilot.campaign.flights import install_worker_handlers
    from plume_pilot.running.workers import die_with_parent

    # The worker decides what a Ctrl-C on its terminal means; SIGTERM kills the SITL first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    install_worker_handlers()
    die_with_parent()
    d = Path(work_dir)
    fn, args = pickle.loads((d / "task.pkl").read_bytes())
    res = fn(*args)
    tmp = d / "result.pkl.tmp"
    tmp.write_bytes(pickle.dumps(res))
    tmp.rename(d / "result.pkl")
    return 0


def _stop_event(name: str | None) -> Any:
    if name is None:
        return None
    from distributed import Event, get_client

    return Event(name, client=get_client())


def pack_dir(d: Path) -> bytes:
    """The directory's files as tar.gz bytes (paths relative to it)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        for p in sorted(d.rglob("*")):
            if p.is_file():
                tar.add(p, arcname=str(p.relative_to(d)), recursive=False)
    return buf.getvalue()


def unpack_dir(data: bytes, d: Path) -> None:
    """Undo :func:`pack_dir` into ``d``; members that would land outside it are refused."""
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        if hasattr(tarfile, "data_filter"):
            tar.extractall(d, filter="data")
        else:  # pragma: no cover - Python before 3.11.4
            root = d.resolve()
            for m in tar.getmembers():
                if not (m.isfile() or m.isdir()) or not (root / m.name).resolve().is_relative_to(root):
                    raise ValueError(f"flight logs: refused member {m.name!r}")
            tar.extractall(d)


def fly_on_worker(
    stop_name: str | None, fn: Callable[..., Any], args: tuple, on_progress: Any = None
) -> tuple[Any, bytes]:
    """On a worker: ``fn(args[0], LOGS, *args[2:])`` in a child process, where ``LOGS`` is a
    temporary directory standing in for the flight directory ``args[1]``; returns the result
    and ``LOGS`` packed. Raises :class:`FlightStopped` if the run's stop event is set first,
    ``RuntimeError`` (with the child's output) if the child fails."""
    stop = _stop_event(stop_name)
    with tempfile.TemporaryDirectory(prefix="plume-pilot-flight-") as tmp:
        d = Path(tmp)
        logs = d / "logs"
        logs.mkdir()
        (d / "task.pkl").write_bytes(pickle.dumps((fn, (args[0], str(logs), *args[2:]))))
        with (d / "child.log").open("wb") as log:
            proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(d)],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=d,
            )
        try:
            next_poll = time.monotonic() + _STOP_POLL_S
            while proc.poll() is None:
                try:
                    proc.wait(_WAIT_S)
                except subprocess.TimeoutExpired:
                    pass
                if stop is not None and time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + _STOP_POLL_S
                    if stop.is_set():
                        raise FlightStopped("the campaign was interrupted")
        finally:
            _end(proc)
        result = d / "result.pkl"
        if proc.returncode != 0 or not result.exists():
            text = (d / "child.log").read_text(errors="replace")[-_LOG_TAIL:]
            raise RuntimeError(f"the flight's process exited with code {proc.returncode}:\n{text}")
        return pickle.loads(result.read_bytes()), pack_dir(logs)


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()  # its handler kills the SITL, then the child exits
        try:
            proc.wait(_STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_on_cluster(
    backend: DaskBackend,
    fn: Callable[..., Any],
    tasks: list[tuple],
    on_result: Callable[[Any], None],
    interrupts: Interrupts,
) -> None:
    """``fn(*task)`` for every task on the cluster, each in a child process on a worker; a
    task's second element is its flight directory here, where the logs are unpacked before
    ``on_result(result)`` (inside ``interrupts.deferred()``, as
    :func:`~plume_pilot.running.workers.run_in_workers`). An interruption cancels the
    futures and stops the flights still running on the workers."""
    stop_name = f"plume-pilot-stop-{uuid.uuid4().hex[:12]}"
    dirs = [Path(t[1]) for t in tasks]
    # Results arrive in any order: each carries its task's index (for its flight directory).
    indexed = [(i, (stop_name, fn, tuple(t))) for i, t in enumerate(tasks)]

    def arrived(res: tuple[int, tuple[Any, bytes]]) -> None:
        i, (value, logs) = res
        unpack_dir(logs, dirs[i])
        on_result(value)

    try:
        backend.run(_indexed, indexed, arrived, lambda n: None, interrupts, what="flight")
    except BaseException:
        with interrupts.held():
            try:
                _stop_event_here(backend, stop_name).set()
            except Exception:  # noqa: BLE001 - the flights still end when they finish
                pass
        raise


def _indexed(i: int, task: tuple, on_progress: Any = None) -> tuple[int, tuple[Any, bytes]]:
    return i, fly_on_worker(*task)


def _stop_event_here(backend: DaskBackend, name: str) -> Any:
    from distributed import Event

    return Event(name, client=backend.client)
