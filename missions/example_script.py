"""A mission scripted in Python with the same public parts ``plume-pilot fly`` uses.

Instead of hovering until odour arrives, this mission first sweeps crosswind (growing
zigzag) until the first detection, then hands over to the moth navigator; everything else
(take-off, failsafes, geofence clamping, arrival, end action, Ctrl-C -> hold, exit codes)
is the stock runner's, and it logs as ``fly`` does, through the same call
(:func:`plume_pilot.flight.fly_mission` with ``runner=``): ``flight.tlog``,
``trajectory.csv``, ``events.log`` and ``summary.json`` in ``--log DIR`` (default
``./flight-logs/<timestamp>``).

    .venv/bin/python missions/example_script.py --connect udpin:0.0.0.0:14540 --log flight-logs/sweep

Try it against the bundled SITL (two terminals):

    .venv/bin/plume-pilot sitl --scenario missions/sitl/demo.yaml --mavlink udpout:127.0.0.1:14540
    .venv/bin/python missions/example_script.py --connect udpin:127.0.0.1:14540 --log flight-logs/sweep

(the default mission, ``missions/example.yaml``, states the bundled SITL world's threshold).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from plume_common import resources
from plume_common.dataconf import ConfigError
from plume_pilot.flight import TLOG_NAME, StopRequest, default_log_dir, fly_mission
from plume_pilot.mission import (
    MissionEnd,
    MissionRunner,
    Outcome,
    WideCast,
    WideCastConfig,
    check_flyable,
    load_mission,
)
from plume_pilot.vehicle import Telemetry, VehicleError
from plume_pilot.vehicle.mavlink import MavlinkVehicle

SWEEP = WideCastConfig(leg_s=6.0, growth=1.3, speed_m_s=0.8, max_s=90.0)


def sweep_until_odour(runner: MissionRunner, sweep: WideCastConfig) -> None:
    """Crosswind zigzag until the odour threshold is crossed (or the sweep times out)."""
    m, fs, detector = runner.mission, runner.mission.failsafes, runner.detector
    tel = runner.vehicle.telemetry()
    cast = WideCast(sweep, tel.t_s)
    runner.event("sweeping crosswind for the plume")
    while True:
        tel = runner.fly_step(tel)  # link, takeover, battery, geofence, max time
        # A stale reading (sensor gone quiet) is no detection, as in the stock search.
        if tel.odour is not None and detector.is_fresh(tel.odour_age_s) and tel.odour >= detector.threshold:
            runner.event(f"odour {tel.odour:.3g}: handing over to the navigator")
            return
        if cast.expired(tel.t_s):
            raise MissionEnd(Outcome.PLUME_LOST, "crosswind sweep found no odour", sweep.then)
        wind = tel.wind_ned_m_s if tel.wind_valid(fs.wind_stale_s, fs.max_wind_m_s) else (0.0, 0.0)
        runner.command(*cast.velocity(tel.t_s, wind), m.search_altitude_m)
        runner.record(tel, False)


class SweepFirstRunner(MissionRunner):
    """The stock runner with a crosswind sweep before the navigator's search."""

    def search(self) -> Telemetry:
        sweep_until_odour(self, SWEEP)
        return super().search()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="udpin:0.0.0.0:14540", help="MAVLink connection, as fly's")
    ap.add_argument("--mission", help="mission YAML (default: the bundled missions/example.yaml)")
    ap.add_argument("--log", help="log directory (default: ./flight-logs/<timestamp>)")
    ap.add_argument("--timeout", type=float, default=15.0, help="connection timeout, s")
    ap.add_argument("--lockstep", action="store_true", help="the autopilot is plume-pilot sitl --lockstep")
    ap.add_argument("--quiet", action="store_true", help="no status lines")
    args = ap.parse_args(argv)
    try:
        mission = load_mission(
            resources.resolve(args.mission) if args.mission else resources.example_mission()
        )
        check_flyable(mission)  # e.g. sensor.threshold unset
        log_dir = Path(args.log) if args.log else default_log_dir()
        vehicle = MavlinkVehicle(args.connect, tlog=log_dir / TLOG_NAME, lockstep=args.lockstep)
    except (ConfigError, ValueError) as e:  # bad mission file or connection string
        print(f"error: {e}", file=sys.stderr)
        return 2
    # Ctrl-C (or SIGTERM) in flight: the runner holds and ends; while connecting: abort.
    stop, flying = StopRequest(), threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        if flying.is_set():
            stop.set("Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name)
        else:
            raise KeyboardInterrupt

    prev = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        res = fly_mission(
            mission,
            vehicle,
            log_dir,
            runner=SweepFirstRunner,
            quiet=args.quiet,
            connect_timeout_s=args.timeout,
            stop_event=stop,
            on_connected=flying.set,
        )
    except VehicleError as e:  # no connection: summary.json says why
        print(e, file=sys.stderr)
        return 3
    except KeyboardInterrupt:  # Ctrl-C while connecting: nothing to hold yet
        return 130
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
    out = res.outcome
    print(f"outcome: {out.outcome} ({out.reason}); logs in {log_dir}")
    if res.log_errors:  # disk full: as fly, the record is not whole
        print(f"error: logs incomplete: {'; '.join(res.log_errors)}", file=sys.stderr)
        return 3 if out.exit_code in (0, 1) else out.exit_code
    return out.exit_code


if __name__ == "__main__":
    sys.exit(main())
