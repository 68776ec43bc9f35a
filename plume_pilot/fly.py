"""``plume-pilot fly``: connect to an autopilot, fly a mission, write the logs.

Logs (in ``--log DIR``, default ``./flight-logs/<timestamp>``): ``flight.tlog`` (every
MAVLink frame received and sent, the standard telemetry-log format pymavlink, MAVProxy and
mavlogdump read), ``trajectory.csv`` (one row per navigator step) and ``summary.json``
(outcome, times, metrics). Exit codes: 0 arrival declared, 1 mission ended safely without
arrival, 2 bad input, 3 link or vehicle failure, 130 interrupted (Ctrl-C: hold, then exit).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from plume_pilot.dataconf import ConfigError
from plume_pilot.metrics import flight_metrics
from plume_pilot.mission import SAMPLE_FIELDS, Mission, MissionRunner, Outcome, Sample, load_mission
from plume_pilot.vehicle import DEFAULT_CONNECT, Vehicle, VehicleError
from plume_pilot.vehicle.mavlink import MavlinkVehicle, normalize_url


class FlightLog:
    """Trajectory CSV writer plus the in-memory samples the summary is computed from."""

    def __init__(self, directory: Path | None) -> None:
        self.dir = directory
        self.samples: list[Sample] = []
        self._f = None
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)
            self._f = open(directory / "trajectory.csv", "w", newline="")
            self._w = csv.writer(self._f)
            self._w.writerow(SAMPLE_FIELDS)

    def add(self, s: Sample) -> None:
        self.samples.append(s)
        if self._f is not None:
            self._w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in asdict(s).values()])

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def search_metrics(samples: list[Sample], runner: MissionRunner) -> dict:
    """Metrics of the search (first detection -> end) with plume_pilot.metrics.

    The pilot cannot know the source, so the frame is estimated: origin at the end of the
    search, x along the mean measured wind. Length, time and lateral deviation do not depend
    on the origin; ``crossed``/success need the truth (the SITL's truth file reports it)."""
    rows = [s for s in samples
            if s.phase in ("SEARCH", "WIDE_CAST", "WIND_HOLD") and math.isfinite(s.north_m)]
    out: dict = {k: (float(v[0]) if v.dtype.kind == "f" else int(v[0]))
                 for k, v in runner.navigator.counters().items()}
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
    out.update({
        "trajectory_length_m": fm.trajectory_length_m, "flight_time_s": fm.flight_time_s,
        "lateral_deviation": fm.lateral_deviation,
        "mean_wind_ned_m_s": [float(mean_w[0]), float(mean_w[1])],
        "end_ned_m": [float(ne[-1, 0]), float(ne[-1, 1])],
    })
    return out


@dataclass
class FlightResult:
    outcome: Outcome
    summary: dict
    log_dir: Path | None
    stream: dict


class _Status:
    """Terse status lines on change; a one-line live status when stderr is a terminal."""

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.out = stream or sys.stderr
        self.quiet = quiet
        self.tty = self.out.isatty() and not quiet
        self._last = 0.0
        self._live = False

    def event(self, t_s: float, text: str) -> None:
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
        self.out.write(f"\r\x1b[K t {s.t_s:7.1f}s {s.phase}/{s.nav_phase} "
                       f"N {s.north_m:6.1f} E {s.east_m:6.1f} "
                       f"alt {-s.down_m:4.1f} odour {s.odour:8.3g} {'DET' if s.detected else '   '} "
                       f"t_c {s.t_c_s:.2f}s {s.mode}")
        self.out.flush()
        self._live = True


def fly_mission(mission: Mission, vehicle: Vehicle, log_dir: Path | None = None, *,
                quiet: bool = False, connect_timeout_s: float = 15.0,
                stop_event: threading.Event | None = None, status_stream=None,
                on_connected: Callable[[], None] | None = None) -> FlightResult:
    """Connect, fly ``mission`` and write the CSV and summary into ``log_dir``.

    ``stop_event`` (optional) is polled: setting it is the in-process Ctrl-C. Raises
    :class:`VehicleError` only if the connection cannot be made."""
    log = FlightLog(log_dir)
    status = _Status(quiet, status_stream)
    t_wall0 = time.time()
    try:
        vehicle.connect(timeout_s=connect_timeout_s)
        if on_connected is not None:
            on_connected()
        runner = MissionRunner(mission, vehicle, on_sample=lambda s: (log.add(s), status.sample(s)),
                               on_event=status.event)
        status.event(vehicle.telemetry().t_s, f"connected: {vehicle.autopilot.value} "
                     f"mode {vehicle.telemetry().mode_name}")
        done = threading.Event()
        if stop_event is not None:
            def watch() -> None:
                while not done.is_set():
                    if stop_event.wait(0.05):
                        runner.stop()
                        return
            threading.Thread(target=watch, daemon=True).start()
        try:
            outcome = runner.run()
        finally:
            done.set()
        stream = vehicle.stream_stats()
    finally:
        log.close()
        vehicle.close()
    summary = {
        "mission": mission.name,
        "outcome": outcome.outcome,
        "exit_code": outcome.exit_code,
        "reason": outcome.reason,
        "end_action": outcome.action,
        "autopilot": vehicle.autopilot.value,
        "failsafes": outcome.failsafes,
        "times_s": {
            "start": runner.t_start_s, "takeoff": runner.t_takeoff_s, "search": runner.t_search_s,
            "first_detection": runner.t_first_detection_s, "last_detection": runner.t_last_detection_s,
            "end": outcome.t_end_s, "log_last": log.samples[-1].t_s if log.samples else None,
        },
        "wall_duration_s": time.time() - t_wall0,
        "samples": len(log.samples),
        "metrics": search_metrics(log.samples, runner),
        "source_estimate": {"ned_m": list(runner.peak_odour_ned_m) if runner.peak_odour_ned_m else None,
                            "peak_odour": runner.peak_odour,
                            "how": "position of the strongest odour reading"},
        "setpoint_stream": {k: v for k, v in stream.items() if k != "commands"},
    }
    if log_dir is not None:
        (log_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    return FlightResult(outcome, summary, log_dir, stream)


def _json_default(o: object) -> object:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def default_log_dir(base: str = "flight-logs") -> Path:
    return Path(base) / time.strftime("%Y%m%d-%H%M%S")


def run_fly(args: argparse.Namespace) -> int:
    try:
        mission = load_mission(args.mission) if args.mission else Mission()
        url = normalize_url(args.connect)
    except (ConfigError, ValueError) as e:
        print(f"plume-pilot fly: error: {e}", file=sys.stderr)
        return 2
    log_dir = Path(args.log) if args.log else default_log_dir()
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"plume-pilot fly: error: --log {log_dir}: cannot create the directory "
              f"({e.strerror or e})", file=sys.stderr)
        return 2
    vehicle = MavlinkVehicle(url, tlog=log_dir / "flight.tlog")
    stop = threading.Event()
    flying = threading.Event()

    def on_sigint(*_: object) -> None:
        # In flight: hold, then exit cleanly (the runner polls the flag in vehicle time).
        # Still connecting: just abort.
        if flying.is_set():
            stop.set()
        else:
            raise KeyboardInterrupt
    # SIGTERM (systemd / docker stopping the service) as Ctrl-C: hold, not a silent death
    # that leaves the autopilot in offboard waiting for its setpoint-loss failsafe.
    sigs = (signal.SIGINT, signal.SIGTERM)
    prev = {s: signal.getsignal(s) for s in sigs}
    for s in sigs:
        signal.signal(s, on_sigint)
    try:
        res = fly_mission(mission, vehicle, log_dir, quiet=args.quiet, stop_event=stop,
                          connect_timeout_s=args.timeout, on_connected=flying.set)
    except VehicleError as e:
        print(f"plume-pilot fly: {e}", file=sys.stderr)
        return 3
    finally:
        for s in sigs:
            signal.signal(s, prev[s])
    o = res.outcome
    print(f"outcome: {o.outcome} ({o.reason}); end action {o.action}; logs in {log_dir}")
    return o.exit_code


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly", help="fly a plume-search mission on a real or simulated autopilot",
        description="Connect to a PX4 or ArduPilot autopilot over MAVLink, take off, search the "
                    "odour plume with the moth strategy and land or return. Exit codes: 0 arrival, "
                    "1 ended safely without arrival, 2 bad input, 3 link/vehicle failure, "
                    "130 interrupted.")
    p.add_argument("--connect", default=DEFAULT_CONNECT,
                   help=f"MAVLink connection (pymavlink or MAVSDK form), default {DEFAULT_CONNECT}")
    p.add_argument("--mission", help="mission YAML (default: built-in defaults)")
    p.add_argument("--log", help="log directory (default ./flight-logs/<timestamp>)")
    p.add_argument("--timeout", type=float, default=15.0, help="connection timeout, s (default 15)")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.set_defaults(func=run_fly)


# ----------------------------------------------------------------------------- bench

def bench_fly(speed: float, n_flights: int, *, autopilot: str = "px4",
              scenario: str | Path | None = None, mission: str | Path | None = None,
              seed: int = 0) -> dict:
    """Fly ``n_flights`` consecutive SITL flights at ``speed`` x real time and report the
    setpoint rate and command latency sustained in vehicle time, and the setpoint-loss
    failsafes the SITL's truth file records (PX4 offboard loss / ArduPilot GUIDED timeout;
    there should be none).

    Rates are counted in the pilot's estimate of vehicle time at each send: mean, worst and
    1st-percentile setpoints per vehicle second (sliding 1-s windows), windows below 10 Hz,
    longest gap. Latency is COMMAND_LONG -> COMMAND_ACK, in vehicle and wall seconds.
    Each flight is ``missions/bench.yaml`` (take off, <= 25 s of search, land) in
    ``missions/sitl/demo.yaml`` with seed ``seed + i``."""
    import tempfile

    from plume_pilot.demo import BENCH_MISSION, DEMO_SCENARIO, SitlProcess

    scen = Path(scenario or DEMO_SCENARIO)
    mis = load_mission(mission or BENCH_MISSION)
    flights = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n_flights):
            truth = Path(tmp) / f"truth{i}.jsonl"
            sitl_log = Path(tmp) / f"sitl{i}.log"
            vehicle = MavlinkVehicle("udpin:127.0.0.1:0")
            port = vehicle.open()
            try:
                with SitlProcess(scen, port, speed=speed, autopilot=autopilot, seed=seed + i, truth=truth,
                                 log=sitl_log) as sitl:
                    res = fly_mission(mis, vehicle, None, quiet=True)
            except VehicleError as e:
                tail = sitl_log.read_text()[-2000:] if sitl_log.exists() else ""
                flights.append({"outcome": f"link failure: {e}", "sitl_returncode": sitl.returncode,
                                "sitl_log_tail": tail, "offboard_loss_failsafes": 0,
                                "command_latency_vehicle_s": [], "command_latency_wall_s": [],
                                "mean_rate_hz": None})
                continue
            events = [json.loads(line) for line in truth.read_text().splitlines() if line.strip()]
            # PX4 offboard loss, or ArduPilot's GUIDED velocity timeout: the setpoint stream
            # starved in the autopilot's own clock.
            lost = sum(1 for e in events if e.get("type") == "event"
                       and e.get("event") in ("offboard_loss_failsafe", "guided_timeout"))
            lat = res.stream["commands"]
            flights.append({
                "outcome": res.outcome.outcome,
                "mean_rate_hz": res.stream.get("mean_rate_hz"),
                "min_rate_1s_hz": res.stream.get("min_rate_1s_hz"),
                "p01_rate_1s_hz": res.stream.get("p01_rate_1s_hz"),
                "windows_1s": res.stream.get("windows_1s", 0),
                "windows_below_10hz": res.stream.get("windows_below_10hz", 0),
                "max_gap_s": res.stream.get("max_gap_s"),
                "command_latency_vehicle_s": [c["vehicle_s"] for c in lat],
                "command_latency_wall_s": [c["wall_s"] for c in lat],
                "offboard_loss_failsafes": lost,
            })
    lat_v = [x for f in flights for x in f["command_latency_vehicle_s"]]
    lat_w = [x for f in flights for x in f["command_latency_wall_s"]]
    fin = [f for f in flights if f["mean_rate_hz"] is not None and math.isfinite(f["mean_rate_hz"])]
    return {
        "speed": speed, "n_flights": n_flights, "autopilot": autopilot,
        "setpoint_rate_hz_mean": float(np.mean([f["mean_rate_hz"] for f in fin])) if fin else float("nan"),
        "setpoint_rate_hz_worst_1s": float(min(f["min_rate_1s_hz"] for f in fin)) if fin else float("nan"),
        "setpoint_rate_hz_p01_1s": float(min(f["p01_rate_1s_hz"] for f in fin)) if fin else float("nan"),
        "setpoint_windows_1s": int(sum(f["windows_1s"] for f in fin)),
        "setpoint_windows_below_10hz": int(sum(f["windows_below_10hz"] for f in fin)),
        "setpoint_max_gap_s": float(max(f["max_gap_s"] for f in fin)) if fin else float("nan"),
        "command_latency_vehicle_s_median": float(np.median(lat_v)) if lat_v else float("nan"),
        "command_latency_vehicle_s_max": float(np.max(lat_v)) if lat_v else float("nan"),
        "command_latency_wall_s_median": float(np.median(lat_w)) if lat_w else float("nan"),
        "offboard_loss_failsafes": int(sum(f["offboard_loss_failsafes"] for f in flights)),
        "outcomes": [f["outcome"] for f in flights],
        "failures": [f for f in flights if f["outcome"].startswith("link failure")],
    }
