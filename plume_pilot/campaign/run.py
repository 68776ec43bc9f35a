"""Running a campaign: its flights in worker processes, W at a time, a progress line per
finished flight, every finished flight kept as it finishes, the report at the end.

Each flight is a worker's task (:func:`flight_task`): the full loop against its own SITL
subprocess, then (unless the file says ``ideal: false``) the ideal vehicle and the
straight-upwind baseline in the same world. An interruption (SIGINT or SIGTERM) drops the
flights not finished, stops the workers (each kills its SITL subprocess first, and a SITL
whose worker died anyway is killed by the kernel, or stops at its ``--duration``
backstop), keeps every finished flight and raises
:class:`~plume_pilot.running.workers.RunInterrupted`; ``resume`` flies the rest.

With a ``backend`` (a Dask cluster, ``plume_pilot.campaign.dask``) the same tasks run on
the cluster's workers instead, with the same records, progress and interruption.
"""

from __future__ import annotations

import errno
import math
import multiprocessing
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from plume_pilot.campaign import report
from plume_pilot.campaign.flights import (
    fly_full_loop,
    fly_ideal,
    install_worker_handlers,
    resolve_sitl_mode,
)
from plume_pilot.campaign.spec import Campaign, Flight, pilot_backend_refusal
from plume_pilot.campaign.store import CampaignStore
from plume_pilot.running.progress import Progress
from plume_pilot.running.workers import Interrupts, run_in_workers, warm_before_fork
from sim import kernels


def flight_task(
    flight: Flight,
    flight_dir: str,
    sitl_mode: str,
    speed: float,
    arrival_radius_m: float,
    ideal: bool,
    sitl_baseline: bool = False,
    on_progress: Any = None,
) -> dict:
    """One flight's record: the full loop, then the ideal and baseline flights (and, with
    ``sitl_baseline``, the straight-upwind baseline through the full loop, logs in
    ``flight_dir/upwind``)."""
    if multiprocessing.parent_process() is not None:
        install_worker_handlers()
    d = Path(flight_dir)
    try:
        full = fly_full_loop(flight, d, sitl_mode, speed, arrival_radius_m)
        if sitl_baseline:
            upwind_sitl = fly_full_loop(flight, d / "upwind", sitl_mode, speed, arrival_radius_m, upwind=True)
    except OSError as e:
        # Its logs could not be written (disk full): not a flight to keep; the parent stops
        # the campaign, and --resume flies it again.
        return {"flight": flight.index, "write_error": [e.errno, e.strerror or str(e), str(e.filename or d)]}
    rec: dict = {
        "flight": flight.index,
        "seed": flight.seed,
        "cell": flight.cell,
        "autopilot": flight.autopilot,
        "sitl_mode": sitl_mode,
        "full": full,
    }
    if sitl_baseline:
        rec["upwind_sitl"] = upwind_sitl
    if ideal:
        rec["ideal"] = fly_ideal(flight, arrival_radius_m)
        rec["upwind"] = fly_ideal(flight, arrival_radius_m, upwind=True)
    return rec


class FlightProgress(Progress):
    """A line per finished flight: what it did, the truth's verdict, wall time, ETA (a flight
    takes minutes, so the rate counts from the start)."""

    def __init__(self, total: int, already: int, stream: TextIO | None = None) -> None:
        super().__init__(total, stream)
        self.done = already
        self._first = (self.clock(), already)

    def flight(self, rec: dict) -> None:
        self.done += 1
        f = rec["full"]
        eta = self.eta_s(self.clock())
        cell = " ".join(f"{k}={v}" for k, v in rec["cell"].items())
        line = (
            f"[{self.done}/{self.total}] flight {rec['flight']} seed {rec['seed']} ({cell}): "
            f"{f['outcome']} -> {f['arrival']}; closest {f['closest_approach_m']:.2f} m, "
            f"final {f['final_distance_m']:.1f} m"
        )
        if "ideal" in rec:
            line += f"; ideal {rec['ideal']['arrival']}, upwind {rec['upwind']['arrival']}"
        if "upwind_sitl" in rec:
            line += f"; upwind (SITL) {rec['upwind_sitl']['arrival']}"
        if f["failsafes"]:
            line += f"; failsafes {','.join(f['failsafes'])}"
        line += f"; {f['wall_s']:.0f} s wall"
        if self.done < self.total and math.isfinite(eta):
            line += f", ETA {eta / 60:.1f} min"
        self.write(line)


def run_campaign(
    campaign: Campaign,
    out_dir: str | Path,
    *,
    workers: int = 1,
    resume: bool = False,
    sitl_mode: str | None = None,
    speed: float | None = None,
    stream: TextIO | None = None,
    stop_after_flights: int | None = None,
    make_report: bool = True,
    backend: Any = None,
) -> Path:
    """Fly (or, with ``resume``, complete) ``campaign`` into ``out_dir``; returns it.

    ``sitl_mode``/``speed`` override the file's ``sitl`` section. ``stop_after_flights``
    ends the run after that many new flights (as an interruption would), leaving a
    resumable directory. Raises ``RunInterrupted`` on SIGINT/SIGTERM (from the main
    thread), ``ConfigError`` for a ``resume`` of a different campaign, ``ValueError`` for a
    SITL mode this harness cannot run, ``OSError`` for a file that could not be written (a
    full disk: the flights finished before it are kept, ``resume`` flies the rest).
    ``backend``: a :class:`~plume_pilot.running.dask_backend.DaskBackend` to fly on instead
    of local worker processes (``workers`` is then unused)."""
    if workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    t0 = time.monotonic()
    mode, speed = _sitl(campaign, sitl_mode, speed)
    store = CampaignStore(out_dir, campaign, mode)
    out = stream if stream is not None else sys.stderr

    def kept() -> str:
        done = len(store.finished())
        return f"{done} of {campaign.n_flights} flights kept in {store.out}; --resume completes the campaign"

    with Interrupts() as interrupts:
        store.open(resume)
        with interrupts.keeping(store.close, kept):
            done = store.finished()
            todo = [i for i in range(campaign.n_flights) if i not in done]
            if stop_after_flights is not None:
                todo = todo[:stop_after_flights]
            _announce(out, campaign, len(done), mode, speed, workers, backend, store.out)
            prog = FlightProgress(campaign.n_flights, len(done), out)

            def keep(rec: dict) -> None:
                if "write_error" in rec:
                    no, why, where = rec["write_error"]
                    raise OSError(no or errno.EIO, f"flight {rec['flight']}: {why}", where)
                store.add(rec)
                prog.flight(rec)

            tasks = [_task(campaign, i, str(store.prepare(i)), mode, speed) for i in todo]
            if tasks:
                _fly(tasks, workers, backend, keep, interrupts)
    if store.complete():
        store.assemble()
        if make_report:
            report.write_report(store.out, campaign, store.records(), mode, time.monotonic() - t0, speed)
    return store.out


def _sitl(campaign: Campaign, sitl_mode: str | None, speed: float | None) -> tuple[str, float]:
    """The SITL mode and speed flown (the arguments over the file's ``sitl``); ValueError
    for a mode this harness cannot run or the pilot backend refuses."""
    opts = campaign.spec.sitl
    mode = resolve_sitl_mode(sitl_mode or opts.mode)
    speed_ = opts.speed if speed is None else speed
    bad = pilot_backend_refusal(campaign.spec.pilot_backend, mode, speed_)
    if bad:
        raise ValueError(f"pilot backend {campaign.spec.pilot_backend}: {bad}")
    return mode, speed_


def _fly(
    tasks: list[tuple], workers: int, backend: Any, keep: Callable[[dict], None], interrupts: Interrupts
) -> None:
    """Fly ``tasks`` on the cluster of ``backend``, else in local worker processes, each
    record to ``keep`` as it finishes."""
    if backend is not None:
        from plume_pilot.campaign.dask import run_on_cluster

        run_on_cluster(backend, flight_task, tasks, keep, interrupts)
    else:
        warm_before_fork(kernels.warm_up)
        run_in_workers(flight_task, tasks, min(workers, len(tasks)), keep, lambda n: None, interrupts)


def _announce(
    out: TextIO,
    campaign: Campaign,
    n_done: int,
    mode: str,
    speed: float,
    workers: int,
    backend: Any,
    to: Path,
) -> None:
    """The campaign's first line: what is flown, how, where to."""
    where = (
        f"{workers} worker(s)"
        if backend is None
        else f"Dask scheduler {backend.address} ({backend.n_workers()} workers)"
    )
    out.write(
        f"campaign {campaign.spec.name}: {campaign.n_flights} flights over {len(campaign.cells)} "
        f"cells, {n_done} already done, SITL {mode}"
        f"{f' x{speed:g}' if mode == 'speed' else ''}, pilot {campaign.spec.pilot_backend}, "
        f"{where} -> {to}\n"
    )
    out.flush()


def _task(campaign: Campaign, i: int, flight_dir: str, mode: str, speed: float) -> tuple:
    """:func:`flight_task`'s arguments for flight ``i``."""
    spec = campaign.spec
    return (
        campaign.flight(i),
        flight_dir,
        mode,
        speed,
        spec.arrival_radius_m,
        spec.ideal,
        spec.sitl_baseline,
    )
