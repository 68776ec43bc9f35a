"""``plume-pilot fly``: connect to an autopilot, fly a mission, write the logs.

Logs (in ``--log DIR``, default ``./flight-logs/<timestamp>``): ``flight.tlog`` (every
MAVLink frame received and sent, the standard telemetry-log format pymavlink, MAVProxy and
mavlogdump read), ``trajectory.csv`` (one row per navigator step), ``events.log`` (the
status lines, written with ``--quiet`` too) and ``summary.json`` (outcome, times,
metrics). Exit codes: 0 arrival declared, 1 mission ended safely without arrival, 2 bad
input, 3 link or vehicle failure, 130 interrupted (Ctrl-C: hold, then exit).

``--odour serial:...`` / ``udp:...`` reads the odour from a sensor on the companion computer
(:mod:`plume_pilot.sensors`) in place of the autopilot's NAMED_VALUE_FLOAT "ODOR"; the
source's counts (readings, malformed) are printed after the outcome. ``--wind serial:...`` /
``udp:...`` likewise reads the wind from an onboard anemometer (:mod:`plume_pilot.sensors.wind`)
in place of the autopilot's WIND_COV / WIND.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from plume_pilot.cli.common import BUNDLED, HelpFormatter, cli_error, end_action_text, positive_float
from plume_pilot.vehicle import DEFAULT_CONNECT, Vehicle

if TYPE_CHECKING:
    from plume_pilot.flight import FlightResult, StopRequest
    from plume_pilot.sensors.input import OdourSpec


def odour_spec(text: str) -> OdourSpec:
    """argparse type for --odour: a bad source is bad input (exit 2, naming the option)."""
    from plume_pilot.sensors.input import parse_odour_spec

    try:
        return parse_odour_spec(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("odour: ")) from None


def wind_spec(text: str) -> OdourSpec:
    """argparse type for --wind: a bad source is bad input (exit 2, naming the option)."""
    from plume_pilot.sensors.input import parse_wind_spec

    try:
        return parse_wind_spec(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("wind: ")) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly",
        help="fly a plume-search mission on a real or simulated autopilot",
        description="Connect to a PX4 or ArduPilot autopilot over MAVLink, take off, search the "
        "odour plume with the moth strategy and land or return. Exit codes: 0 arrival, "
        "1 ended safely without arrival, 2 bad input, 3 link/vehicle failure, "
        "130 interrupted.",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--connect",
        default=DEFAULT_CONNECT,
        help="MAVLink connection (pymavlink or MAVSDK form: udpin:HOST:PORT, "
        "udpin://HOST:PORT, udp://:PORT, serial:///dev/ttyUSB0:57600)",
    )
    p.add_argument(
        "--mission",
        help="mission YAML (default: the bundled missions/example.yaml, whose sensor.threshold is the "
        f"bundled SITL world's; {BUNDLED.format(example='missions/demo.yaml')})",
    )
    p.add_argument("--log", help="log directory (default: ./flight-logs/<timestamp>)")
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=15.0,
        help="how long to wait for the autopilot's heartbeat, s (> 0)",
    )
    p.add_argument("--quiet", action="store_true", help="no status lines")
    _register_link(p)
    _register_sensors(p)
    p.set_defaults(func=run_fly)


def _register_link(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="the autopilot is the bundled SITL in lockstep (plume-pilot sitl --lockstep): "
        "consume its vehicle time in order, so it waits for the pilot",
    )
    p.add_argument(
        "--backend",
        choices=("pymavlink", "mavsdk"),
        default="pymavlink",
        help="the MAVLink client under the pilot: pymavlink (the default; tlog, signing, "
        "lockstep) or mavsdk (MAVSDK 4.x, pip install 'plume-pilot[mavsdk]': its Action and "
        "Offboard plugins fly, its MavlinkDirect feeds the telemetry; the tlog through its "
        "raw connection, which also gates it for --lockstep; no signing; a listening --connect "
        "needs a fixed port)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="KEY",
        help="sign MAVLink 2 (the autopilot's key; as plume-pilot sitl --signing-key: "
        "64 hex digits, or a passphrase, key = SHA-256)",
    )


def _register_sensors(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--odour",
        type=odour_spec,
        default="mavlink",  # argparse passes a string default through the type too
        metavar="SOURCE",
        help='where odour readings come from: mavlink (NAMED_VALUE_FLOAT "ODOR" through the '
        "autopilot, the default); serial:PATH[:BAUD] (a sensor on the companion computer, one "
        "ASCII reading per line: '<value>' or '<sensor_time_s> <value>', baud default 115200); "
        'udp:HOST:PORT (one JSON reading per datagram: {"value": 1.23} with optional "t_s"). '
        "Readings are stamped on arrival with vehicle time; malformed ones are counted and "
        "ignored",
    )
    p.add_argument(
        "--wind",
        type=wind_spec,
        default="mavlink",
        metavar="SOURCE",
        help="where the wind comes from: mavlink (the autopilot's estimate, WIND_COV / WIND, the "
        "default); serial:PATH[:BAUD] (an anemometer on the companion computer, one ASCII reading "
        "per line: '<north_m_s> <east_m_s>' or '<sensor_time_s> <north_m_s> <east_m_s>'); "
        'udp:HOST:PORT (one JSON reading per datagram: {"north_m_s": 0.1, "east_m_s": 2.0} with '
        'optional "t_s"; what plume-pilot sitl --anemometer sends). The air velocity in local NED, '
        "where it blows TO; stamped and checked as --odour readings are, and a reading older than "
        "the mission's failsafes.wind_stale_s holds the vehicle",
    )


_error = functools.partial(cli_error, "fly")


def _inputs(args: argparse.Namespace) -> tuple | int:
    """The mission, the connection and the signing key, or the exit code of bad input."""
    from plume_common import resources
    from plume_common.dataconf import ConfigError
    from plume_common.signing import parse_signing_key
    from plume_pilot.mission import check_flyable, load_mission
    from plume_pilot.vehicle.mavlink import check_resolves, normalize_url

    try:
        mission = load_mission(
            resources.resolve(args.mission) if args.mission else resources.example_mission()
        )
        check_flyable(mission)
    except (ConfigError, ValueError) as e:
        return _error(str(e))
    try:
        url = normalize_url(args.connect)
        check_resolves(url)  # a name that cannot resolve is bad input, not a missing heartbeat
    except ValueError as e:
        return _error(f"--connect: {e}")
    try:
        key = parse_signing_key(args.signing_key) if args.signing_key is not None else None
    except ValueError as e:
        return _error(f"--signing-key: {e}")
    if args.backend == "mavsdk":
        bad = backend_refusal(args, url)
        if bad:
            return _error(f"--backend mavsdk: {bad}")
    return mission, url, key


def _sensors(args: argparse.Namespace) -> tuple | int:
    """The onboard odour and wind sources (None: through the autopilot), opened, or 2."""
    # Opened before the link: a missing device or a taken port fails at once.
    try:
        source = args.odour.open()
    except OSError as e:
        return _error(f"--odour {args.odour}: cannot open ({e.strerror or e})")
    try:
        anemometer = args.wind.open()
    except OSError as e:
        if source is not None:
            source.close()
        return _error(f"--wind {args.wind}: cannot open ({e.strerror or e})")
    return source, anemometer


def _vehicle(args: argparse.Namespace, url: str, key: bytes | None, log_dir: Path, sensors: tuple):  # noqa: ANN202
    from plume_pilot.sensors import OdourVehicle
    from plume_pilot.vehicle.mavlink import MavlinkVehicle

    source, anemometer = sensors
    vehicle: Vehicle
    try:
        if args.backend == "mavsdk":
            from plume_pilot.vehicle.mavsdk import MavsdkVehicle

            vehicle = MavsdkVehicle(
                url, log_path=log_dir / "mavsdk.log", tlog=log_dir / "flight.tlog", lockstep=args.lockstep
            )
        else:
            vehicle = MavlinkVehicle(
                url, tlog=log_dir / "flight.tlog", lockstep=args.lockstep, signing_key=key
            )
    except BaseException:
        for s in sensors:
            if s is not None:
                s.close()
        raise
    if source is not None or anemometer is not None:
        vehicle = OdourVehicle(vehicle, source, wind=anemometer)
    return vehicle


def _signal_handler(flying: threading.Event, stop: StopRequest):  # noqa: ANN202
    def on_signal(signum: int, _frame: object) -> None:
        # The signal's name (SIGINT is Ctrl-C or kill -INT: the handler cannot tell which).
        cause = signal.Signals(signum).name
        # In flight: hold, then exit cleanly (the runner polls the flag in vehicle time).
        # Still connecting: just abort.
        if flying.is_set():
            # Said at once (os.write: a handler must not re-enter the buffered stderr); the
            # runner's own END line follows once the vehicle holds.
            os.write(2, f"plume-pilot fly: {cause}: holding the vehicle, then ending the mission\n".encode())
            stop.set(cause)
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt
        else:
            raise KeyboardInterrupt(cause)

    return on_signal


def run_fly(args: argparse.Namespace) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot.flight import StopRequest, default_log_dir, fly_mission
    from plume_pilot.vehicle import VehicleError

    inputs = _inputs(args)
    if isinstance(inputs, int):
        return inputs
    mission, url, key = inputs
    log_dir = Path(args.log) if args.log else default_log_dir()
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return _error(f"--log {log_dir}: cannot create the directory ({e.strerror or e})")
    sensors = _sensors(args)
    if isinstance(sensors, int):
        return sensors
    vehicle = _vehicle(args, url, key, log_dir, sensors)
    stop = StopRequest()
    flying = threading.Event()
    # SIGTERM (systemd / docker stopping the service) like Ctrl-C: hold, not a silent death
    # that leaves the autopilot in offboard waiting for its setpoint-loss failsafe.
    sigs = (signal.SIGINT, signal.SIGTERM)
    prev = {s: signal.getsignal(s) for s in sigs}
    for s in sigs:
        signal.signal(s, _signal_handler(flying, stop))
    waited = threading.Event()  # connected, or gave up: no more waiting notices
    if not args.quiet:
        announce_wait(url, args.timeout, waited, sys.stderr)

    def on_connected() -> None:
        waited.set()
        flying.set()

    try:
        res = fly_mission(
            mission,
            vehicle,
            log_dir,
            quiet=args.quiet,
            stop_event=stop,
            connect_timeout_s=args.timeout,
            on_connected=on_connected,
        )
    except ConfigError as e:  # a mission the runner refuses to fly as it is
        return _error(str(e))
    except VehicleError as e:
        print(f"plume-pilot fly: {e}", file=sys.stderr)
        return 3
    finally:
        waited.set()
        for s in sigs:
            signal.signal(s, prev[s])
    return _reported(res, log_dir, sensors)


def _reported(res: FlightResult, log_dir: Path, sensors: tuple) -> int:
    """The outcome and the onboard sources' counts printed; the exit code."""
    o = res.outcome
    print(f"outcome: {o.outcome} ({o.reason}); {end_action_text(o.action)}; logs in {log_dir}")
    for what, src in zip(("odour", "wind"), sensors, strict=True):
        if src is not None:
            st = src.stats()
            print(
                f"{what} {st['source']}: {st['readings']} readings, {st['malformed']} malformed, "
                f"{st['reordered']} reordered (dropped)"
            )
    if res.log_errors:  # disk full: the flight ended (held) or was over; its record is not whole
        said = "summary.json written" if res.summary_written else "summary.json could not be written either"
        text = f"logs in {log_dir} incomplete ({'; '.join(res.log_errors)}); {said}"
        return _error(text, 3 if o.exit_code in (0, 1) else o.exit_code)
    return o.exit_code


def backend_refusal(args: argparse.Namespace, url: str) -> str | None:
    """Why ``--backend mavsdk`` cannot fly as asked (bad input), or None."""
    if args.signing_key is not None:
        return "no --signing-key (not wired through MAVSDK here)"
    try:
        from plume_pilot.vehicle.mavsdk import mavsdk_url
        from plume_pilot.vehicle.mavsdk.vehicle import import_mavsdk

        mavsdk_url(url)
        import_mavsdk()
    except (ValueError, ImportError) as e:
        return str(e)
    return None


# Wall seconds between the "still waiting" lines while fly waits for a heartbeat.
WAIT_NOTICE_PERIOD_S = 5.0


def announce_wait(url: str, timeout_s: float, done: threading.Event, stream: TextIO) -> threading.Thread:
    """Say at once what ``fly`` waits for, then a line every :data:`WAIT_NOTICE_PERIOD_S`
    until ``done`` is set (connected, or given up) or the timeout has passed: a sign of
    life while nothing else can be shown."""
    stream.write(f"waiting for a heartbeat on {url} (up to {timeout_s:g} s) ...\n")
    stream.flush()

    def loop() -> None:
        t0 = time.monotonic()
        while not done.wait(WAIT_NOTICE_PERIOD_S):
            waited_s = time.monotonic() - t0
            if waited_s >= timeout_s:
                return
            stream.write(f"still waiting for a heartbeat on {url}: {waited_s:.0f} s of {timeout_s:g} s\n")
            stream.flush()

    t = threading.Thread(target=loop, name="fly-wait-notice", daemon=True)
    t.start()
    return t
