"""Fly a mission on a connected vehicle and write its logs: the library under ``plume-pilot fly``.

Logs (in ``log_dir``): ``trajectory.csv`` (one row per navigator step, flushed as written),
``events.log`` (the status lines: phases, failsafes, the arrival and why; written whatever
``quiet`` says, flushed line by line) and ``summary.json`` (outcome, times, metrics); the
vehicle backend writes ``flight.tlog`` (every MAVLink frame received and sent) when asked to
(:data:`TLOG_NAME` in ``log_dir``).

A flight that never connected leaves only ``summary.json`` (outcome ``no_connection`` and
why; plus the tlog of what was sent while trying, if the link opened). A log that cannot
be written (disk full) never ends in a traceback: the runner holds the vehicle and ends the
flight (exit 3), and the summary says which file failed (``log_errors``), or, if it could
not be written either, :attr:`FlightResult.log_errors` does.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from plume_pilot.metrics import flight_metrics
from plume_pilot.mission import (
    SAMPLE_FIELDS,
    Mission,
    MissionResult,
    MissionRunner,
    Outcome,
    Sample,
    sample_values,
)
from plume_pilot.navigation import Strategy
from plume_pilot.running.files import json_default
from plume_pilot.vehicle import Vehicle, VehicleError

# The vehicle backend's log in a flight's log directory (MavlinkVehicle(tlog=...)).
TLOG_NAME = "flight.tlog"
# The status lines of a flight, as the console shows them, in its log directory.
EVENTS_NAME = "events.log"
# The outcome of a flight whose vehicle never answered (no mission Outcome: nothing flew).
NO_CONNECTION = "no_connection"


class FlightLog:
    """Trajectory CSV writer plus the in-memory samples the summary is computed from.

    The directory is made at once (the vehicle's tlog goes there when the link opens), the
    CSV only by :meth:`open`, once the vehicle has answered. Each row is flushed: a full disk
    fails the row that does not fit (``add`` raises; the runner holds), never a later close.
    """

    def __init__(self, directory: Path | None) -> None:
        self.dir = directory
        self.samples: list[Sample] = []
        self.error: str | None = None  # why the CSV stopped (None: it has not)
        self.rows = 0  # written whole
        self._f: TextIO | None = None
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)

    def open(self) -> None:
        if self.dir is None:
            return
        try:
            self._f = open(self.dir / "trajectory.csv", "w", newline="")  # noqa: SIM115 - close()
            self._w = csv.writer(self._f)
            self._w.writerow(SAMPLE_FIELDS)
            self._f.flush()
        except OSError as e:
            self._fail(e)
            raise

    def add(self, s: Sample) -> None:
        self.samples.append(s)
        if self.error is not None:
            raise OSError(self.error)  # the CSV could not even be opened: no flight without it
        if self._f is not None:
            try:
                self._w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in sample_values(s)])
                self._f.flush()
            except OSError as e:
                self._fail(e)
                raise
            self.rows += 1

    def _fail(self, e: OSError) -> None:
        if self.error is None:
            self.error = f"trajectory.csv: {e.strerror or e} (after {self.rows} rows)"
        self.close()

    def close(self) -> None:
        """Never raises: what did not fit is lost either way, and :attr:`error` says so."""
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError as e:
                if self.error is None:
                    self.error = f"trajectory.csv: {e.strerror or e}"


def search_metrics(samples: list[Sample], runner: MissionRunner) -> dict:
    """Metrics of the search (first detection -> end) with plume_pilot.metrics.

    The pilot cannot know the source, so the frame is estimated: origin at the end of the
    search, x along the mean measured wind. Length, time and lateral deviation do not depend
    on the origin; ``crossed``/success need the truth (the SITL's truth file reports it)."""
    rows = [
        s for s in samples if s.phase in ("SEARCH", "WIDE_CAST", "WIND_HOLD") and math.isfinite(s.north_m)
    ]
    out: dict = {
        k: (float(v[0]) if v.dtype.kind == "f" else int(v[0])) for k, v in runner.navigator.counters().items()
    }
    if len(rows) < 2:
        return out
    t = np.array([s.t_s for s in rows])
    ne = np.array([[s.north_m, s.east_m] for s in rows])
    w = np.array([[s.wind_n_m_s, s.wind_e_m_s] for s in rows])
    w = w[np.all(np.isfinite(w), axis=1)]
    mean_w = w.mean(axis=0) if len(w) else np.array([1.0, 0.0])
    ux = mean_w / (np.hypot(*mean_w) or 1.0)
    rel = ne - ne[-1]
    xy = np.stack([rel @ ux, rel @ np.array([-ux[1], ux[0]])], axis=1)
    fm = flight_metrics(t, xy, runner.t_first_detection_s)
    out.update(
        {
            "trajectory_length_m": fm.trajectory_length_m,
            "flight_time_s": fm.flight_time_s,
            "lateral_deviation": fm.lateral_deviation,
            "mean_wind_ned_m_s": [float(mean_w[0]), float(mean_w[1])],
            "end_ned_m": [float(ne[-1, 0]), float(ne[-1, 1])],
        }
    )
    return out


@dataclass
class FlightResult:
    """``log_errors``: the logs that could not be written whole (disk full), one line each;
    ``summary_written`` False if ``summary.json`` is one of them."""

    outcome: MissionResult
    summary: dict
    log_dir: Path | None
    stream: dict
    log_errors: list[str] = field(default_factory=list)
    summary_written: bool = True


class EventLog:
    """A flight's status lines in a file, flushed line by line. A failed write is kept in
    :attr:`error`, not raised into the flight: the lines are its narrative, not its control
    (the flight's record is then incomplete, and its summary says so)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.error: str | None = None
        self._f: TextIO | None = None
        try:
            self._f = path.open("w", encoding="utf-8")
        except OSError as e:
            self._failed(e)

    def line(self, text: str) -> None:
        if self._f is None:
            return
        try:
            self._f.write(text)
            self._f.flush()
        except OSError as e:
            self._failed(e)

    def close(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError as e:
                self._failed(e)

    def _failed(self, e: OSError) -> None:
        self.error = self.error or f"{self.path.name}: {e.strerror or e}"
        f, self._f = self._f, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()


class _Status:
    """Terse status lines on change (also into ``events``, quiet or not); a one-line live
    status when stderr is a terminal."""

    def __init__(self, quiet: bool = False, stream=None, events: EventLog | None = None) -> None:
        self.out = stream or sys.stderr
        self.quiet = quiet
        self.events = events
        self.tty = self.out.isatty() and not quiet
        self._last = 0.0
        self._live = False

    def event(self, t_s: float, text: str) -> None:
        if self.events is not None:
            self.events.line(f"[{t_s:8.2f}s] {text}\n")
        if self.quiet:
            return
        if self._live:
            self.out.write("\r\x1b[K")
            self._live = False
        self.out.write(f"[{t_s:8.2f}s] {text}\n")
        self.out.flush()

    def sample(self, s: Sample) -> None:
        if not self.tty or time.monotonic() - self._last < 0.2:
            return
        self._last = time.monotonic()
        self.out.write(
            f"\r\x1b[K t {s.t_s:7.1f}s {s.phase}/{s.nav_phase} "
            f"N {s.north_m:6.1f} E {s.east_m:6.1f} "
            f"alt {-s.down_m:4.1f} odour {s.odour:8.3g} {'DET' if s.detected else '   '} "
            f"t_c {s.t_c_s:.2f}s {s.mode}"
        )
        self.out.flush()
        self._live = True


class StopRequest:
    """A stop asked from outside the flight, and what asked it (``"Ctrl-C"``, ``"SIGTERM"``).
    Used like a ``threading.Event``; ``set`` is safe from a signal handler."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.cause = "Ctrl-C"

    def set(self, cause: str = "Ctrl-C") -> None:
        self.cause = cause
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        return self._event.wait(timeout_s)


def fly_mission(
    mission: Mission,
    vehicle: Vehicle,
    log_dir: Path | None = None,
    *,
    quiet: bool = False,
    connect_timeout_s: float = 15.0,
    stop_event: threading.Event | StopRequest | None = None,
    status_stream=None,
    on_connected: Callable[[], None] | None = None,
    runner: Callable[..., MissionRunner] = MissionRunner,
) -> FlightResult:
    """Connect, fly ``mission`` and write the CSV, the event lines and the summary into
    ``log_dir``.

    ``stop_event`` (optional) is polled: setting it is the in-process Ctrl-C (a
    :class:`StopRequest` also says what asked for the stop, for the outcome's reason).
    ``runner`` builds the runner, as ``runner(mission, vehicle, on_sample=..., on_event=...)``:
    a :class:`MissionRunner` subclass flies a scripted mission with the same logs. Raises
    :class:`VehicleError` only if the connection cannot be made (``summary.json`` then says
    so: outcome ``no_connection``)."""
    log = FlightLog(log_dir)
    t_wall0 = time.time()
    try:
        vehicle.connect(timeout_s=connect_timeout_s)
    except (VehicleError, KeyboardInterrupt) as e:
        vehicle.close()
        _no_connection(log_dir, mission, vehicle, e, time.time() - t_wall0)
        raise
    # Opened once the vehicle answered, as the CSV: a flight that never connected leaves
    # only its summary.
    events = EventLog(log_dir / EVENTS_NAME) if log_dir is not None else None
    status = _Status(quiet, status_stream, events)
    try:
        if on_connected is not None:
            on_connected()

        def on_sample(s: Sample) -> None:
            log.add(s)
            status.sample(s)

        runner_ = runner(mission, vehicle, on_sample=on_sample, on_event=status.event)
        status.event(
            vehicle.telemetry().t_s,
            f"connected: {vehicle.autopilot.value} mode {vehicle.telemetry().mode_name}",
        )
        outcome = _logged_run(runner_, log, status, vehicle, stop_event)
        stream = vehicle.stream_stats()
    finally:
        log.close()
        vehicle.close()
        if events is not None:
            events.close()
    summary = _summary(mission, vehicle, outcome, runner_, log, stream, t_wall0)
    errors = [e for e in (log.error, events and events.error, _tlog_error(vehicle)) if e]
    if errors:
        summary["log_errors"] = errors  # only then: a whole flight's summary is as before
    res = FlightResult(outcome, summary, log_dir, stream, errors)
    if log_dir is not None:
        err = write_summary(log_dir, summary)
        if err is not None:
            res.log_errors.append(err)
            res.summary_written = False
    return res


def _logged_run(
    runner: MissionRunner,
    log: FlightLog,
    status: _Status,
    vehicle: Vehicle,
    stop_event: threading.Event | StopRequest | None,
) -> MissionResult:
    """Open the flight log, then fly: no flight without its record (a log that cannot be
    opened ends it before anything is commanded)."""
    try:
        log.open()
    except OSError:
        outcome = MissionResult(
            Outcome.VEHICLE_ERROR,
            f"flight log write failed ({log.error}); not taking off",
            vehicle.telemetry().t_s,
        )
        status.event(outcome.t_end_s, f"END {outcome.outcome}: {outcome.reason}")
        return outcome
    return _run(runner, stop_event)


def _summary(
    mission: Mission,
    vehicle: Vehicle,
    outcome: MissionResult,
    runner: MissionRunner,
    log: FlightLog,
    stream: dict,
    t_wall0: float,
) -> dict:
    """summary.json's content for a flight that connected (without its log errors)."""
    return {
        "mission": mission.name,
        "outcome": outcome.outcome,
        "exit_code": outcome.exit_code,
        "reason": outcome.reason,
        "end_action": outcome.action,
        "autopilot": vehicle.autopilot.value,
        "failsafes": outcome.failsafes,
        "times_s": {
            "start": runner.t_start_s,
            "takeoff": runner.t_takeoff_s,
            "search": runner.t_search_s,
            "first_detection": runner.t_first_detection_s,
            "last_detection": runner.t_last_detection_s,
            "end": outcome.t_end_s,
            "log_last": log.samples[-1].t_s if log.samples else None,
        },
        "wall_duration_s": time.time() - t_wall0,
        "samples": len(log.samples),
        "metrics": search_metrics(log.samples, runner),
        "source_estimate": source_estimate_summary(runner, mission),
        "setpoint_stream": {k: v for k, v in stream.items() if k != "commands"},
        # Where the odour came from (fly --odour wraps the vehicle), counted after close.
        "odour_source": vehicle.odour_stats() if hasattr(vehicle, "odour_stats") else {"source": "mavlink"},
        "wind_source": vehicle.wind_stats() if hasattr(vehicle, "wind_stats") else {"source": "mavlink"},
    }


def _cause(stop_event: threading.Event | StopRequest) -> str:
    """What asked for the stop, for the runner's reason; a Ctrl-C keeps its plain words."""
    cause = getattr(stop_event, "cause", "")
    return "" if cause == "Ctrl-C" else cause


def _run(runner: MissionRunner, stop_event: threading.Event | StopRequest | None) -> MissionResult:
    """``runner.run()``, with ``stop_event`` watched (set: ``runner.stop()``)."""
    done = threading.Event()
    if stop_event is not None and stop_event.is_set():
        runner.stop(_cause(stop_event))  # asked while connecting: stop before the first step
    if stop_event is not None:

        def watch() -> None:
            while not done.is_set():
                if stop_event.wait(0.05):
                    runner.stop(_cause(stop_event))
                    return

        threading.Thread(target=watch, daemon=True).start()
    try:
        return runner.run()
    finally:
        done.set()


def write_summary(log_dir: Path, summary: dict) -> str | None:
    """``summary.json``, written whole or not at all (temporary file, then rename); returns
    why it could not be written (None: written)."""
    path = log_dir / "summary.json"
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(json.dumps(summary, indent=2, default=json_default))
        os.replace(tmp, path)
    except OSError as e:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        return f"summary.json: {e.strerror or e}"
    return None


def _tlog_error(vehicle: Vehicle) -> str | None:
    link = getattr(vehicle, "link", None)
    err = getattr(link, "log_error", None)
    name = Path(getattr(link, "log_name", "") or TLOG_NAME).name
    return None if err is None else f"{name}: {err.strerror or err}"


def _no_connection(
    log_dir: Path | None, mission: Mission, vehicle: Vehicle, e: BaseException, wall_s: float
) -> None:
    """The summary of a flight that never started: why, and nothing else to read."""
    if log_dir is None:
        return
    interrupted = isinstance(e, KeyboardInterrupt)
    reason = f"interrupted while connecting ({str(e) or 'Ctrl-C'})" if interrupted else str(e)
    summary = {
        "mission": mission.name,
        "outcome": NO_CONNECTION,
        "exit_code": 130 if interrupted else 3,
        "reason": reason,
        "end_action": None,
        "autopilot": None,
        "url": getattr(vehicle, "url", None),
        "wall_duration_s": wall_s,
        "samples": 0,
    }
    write_summary(log_dir, summary)  # nothing else to say if even this does not fit


def source_estimate_summary(runner: MissionRunner, mission: Mission) -> dict:
    """The pilot's source estimate for summary.json: north/east (m, local NED), its
    uncertainty and the plume re-entries it rests on (None values without any detection);
    ``ned_m`` (with the search altitude) for readers of the older summary."""
    est = runner.source_estimate
    out: dict[str, Any] = {
        "north_m": None,
        "east_m": None,
        "uncertainty_m": None,
        "n_reentries": 0,
        "ned_m": None,
        "peak_odour": runner.peak_odour,
        "how": _estimate_how(mission),
    }
    if est is not None:
        out.update(est.as_dict())
        out["ned_m"] = [est.north_m, est.east_m, -mission.search_altitude_m]
    return out


def _estimate_how(mission: Mission) -> str:
    nav = mission.strategy.navigator
    if nav.strategy is Strategy.INFOTAXIS:
        return (
            "maximum of the infotaxis belief over the source position (grid of "
            f"{nav.infotaxis.cell_m:g} m cells in the wind frame of the first detection); "
            "uncertainty: the belief's RMS distance from it"
        )
    return (
        "upwind edge of the detections (wind frame) over the plume re-entries, "
        f"moved {mission.arrival.edge_offset_m:g} m upwind"
    )


def default_log_dir(base: str = "flight-logs") -> Path:
    """``base/<local timestamp>``: where ``plume-pilot fly`` logs when not told."""
    return Path(base) / time.strftime("%Y%m%d-%H%M%S")
