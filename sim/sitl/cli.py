"""The SITL's command line: ``python -m sim.sitl`` runs the bundled autopilot (sim.sitl) on
MAVLink/UDP; ``plume-pilot sitl`` hands its arguments here. Library: ``sim.sitl.launch``.

Exit codes: 0 at ``--duration`` or on SIGINT/SIGTERM, 2 bad input, 3 a link that failed or
output that could not be written whole, 130 interrupted before the run began.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
from typing import TYPE_CHECKING, TextIO

from plume_common import resources
from plume_common.cli import BUNDLED, HelpFormatter

if TYPE_CHECKING:
    from sim.sitl.io_loop import Runner, TruthWriter

# Where the SITL sends MAVLink unless told (PX4 SITL's offboard port).
DEFAULT_URL = "udpout:127.0.0.1:14540"
PROG = "python -m sim.sitl"
DESCRIPTION = (
    "Software-in-the-loop autopilot (PX4 or ArduPilot flavour) flying in the "
    "puff plume and wind model of sim/. Exits 0 at --duration or on SIGINT/SIGTERM; 2 bad "
    "input; 3 a link that failed, or a truth file or log that could not be written whole "
    "(disk full: the simulation runs on for the pilot, what was written is kept)."
)


def _add_clock_options(p: argparse.ArgumentParser) -> None:
    """How sim time runs against wall time: a speed-up, or lockstep with the client."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--speed", type=float, default=None, help="sim time = SPEED x wall time (default: 1)")
    g.add_argument(
        "--lockstep",
        action="store_true",
        help="advance sim time only as fast as the client echoes vehicle time",
    )
    p.add_argument(
        "--lockstep-lead-ms",
        type=int,
        default=100,
        metavar="MS",
        help="lockstep: how far sim time may run ahead of the newest echoed vehicle time, "
        "and the delay at which client messages are applied",
    )
    p.add_argument(
        "--lockstep-idle-s",
        type=float,
        default=1.0,
        metavar="S",
        help="lockstep: wall seconds without a newer echo after which the sim runs on by itself "
        "(named in the truth as lockstep_idle); tests raise it so a slow machine cannot change a flight",
    )


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The SITL's arguments; ``prog`` names the command in usage and errors."""
    p = argparse.ArgumentParser(prog=prog, description=DESCRIPTION, formatter_class=HelpFormatter)
    p.add_argument(
        "--scenario",
        default=None,
        help=f"scenario YAML (default: {resources.default_scenario()}; "
        f"{BUNDLED.format(example='missions/sitl/demo.yaml')})",
    )
    p.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="which autopilot to behave as (modes, commands, failsafes)",
    )
    p.add_argument(
        "--mavlink",
        action="append",
        metavar="URL",
        help="udpout:HOST:PORT or udpin:HOST:PORT (or MAVSDK's udpout://HOST:PORT, "
        f"udpin://HOST:PORT); repeatable (default: {DEFAULT_URL})",
    )
    _add_clock_options(p)
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the wind, the plume and the sensor noise (>= 0)"
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S sim seconds")
    p.add_argument("--truth", default=None, metavar="FILE", help="write ground truth as JSON lines")
    p.add_argument(
        "--port-file",
        default=None,
        metavar="FILE",
        help="once the links are bound, write the local UDP port of the first --mavlink link "
        "(for udpin:127.0.0.1:0, a free port) to FILE",
    )
    p.add_argument(
        "--anemometer",
        default=None,
        metavar="udp:HOST:PORT",
        help="serve the onboard anemometer on this companion port: one JSON datagram per reading, "
        '{"t_s": ..., "north_m_s": ..., "east_m_s": ...} (air velocity, where it blows TO), at '
        "sensors.anemometer.rate_hz; what plume-pilot fly --wind udp:HOST:PORT reads",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="KEY",
        help="MAVLink 2 signing: 64 hex digits, or a passphrase (key = SHA-256)",
    )
    return p


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    """Parse ``argv`` (default: the process's) and run; the exit code."""
    args = build_parser(prog).parse_args(argv)
    try:
        return run(args, prog)
    except KeyboardInterrupt as e:  # before the run's own SIGINT/SIGTERM handler is set
        print(f"interrupted ({e})" if str(e) else "interrupted", file=sys.stderr)
        return 130


def _error(prog: str, text: str, code: int = 2) -> int:
    """Report and return the exit code: 2 bad input, 3 a link that failed while running."""
    _say(f"{prog}: error: {text}")
    return code


# Output that could not be written (the log on a full disk): the exit code says it.
_unwritten: list[str] = []


def _say(text: str, stream_name: str = "stderr") -> None:
    """A line on stderr (or stdout), which may be a log file on a full disk: a write that
    fails is remembered and the stream replaced by the null device, so neither this line nor
    the exit's flush ends the simulation with a traceback."""
    try:
        print(text, file=getattr(sys, stream_name), flush=True)
    except OSError as e:
        _unwritten.append(f"{stream_name}: {e.strerror or e}")
        setattr(sys, stream_name, open(os.devnull, "w"))  # noqa: SIM115 - for the process' life


def _write_port_file(path: str, port: int) -> None:
    """Written whole, then renamed: a reader never sees a partial number."""
    from pathlib import Path

    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(f"{port}\n")
    tmp.replace(p)


class _BadArgument(Exception):
    """An argument the run refuses; its text is the error's."""


def _out_of_range(args: argparse.Namespace, speed: float) -> str | None:
    """The first number argument out of its range, as the error's text (None: all in range)."""
    if not (math.isfinite(speed) and speed > 0):
        return f"--speed must be > 0, got {speed}"
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return f"--duration must be > 0, got {args.duration}"
    if args.seed < 0:  # numpy's SeedSequence takes non-negative integers only
        return f"--seed must be >= 0, got {args.seed}"
    if not 10 <= args.lockstep_lead_ms <= 10_000:
        return f"--lockstep-lead-ms must be in [10, 10000], got {args.lockstep_lead_ms}"
    if not (math.isfinite(args.lockstep_idle_s) and 0 < args.lockstep_idle_s <= 3600):
        return f"--lockstep-idle-s must be in (0, 3600], got {args.lockstep_idle_s}"
    return None


def _links(args: argparse.Namespace) -> tuple[bytes | None, list[str], tuple[str, int] | None]:
    """The signing key, the MAVLink URLs and the anemometer's address the arguments name;
    :class:`_BadArgument` for one that does not parse."""
    from plume_common.connection import normalize_url, udp_host_port
    from plume_common.signing import parse_signing_key

    key = None
    if args.signing_key is not None:
        try:
            key = parse_signing_key(args.signing_key)
        except ValueError as e:
            raise _BadArgument(f"--signing-key: {e}") from e
    try:
        # One parser of connection strings for every face: MAVSDK's udpout://HOST:PORT
        # becomes udpout:HOST:PORT before the sim sees it.
        urls = [normalize_url(u) for u in args.mavlink or [DEFAULT_URL]]
    except ValueError as e:
        raise _BadArgument(f"--mavlink: {e}") from e
    anemometer = None
    if args.anemometer is not None:
        try:
            anemometer = udp_host_port(args.anemometer, "--anemometer")
        except ValueError as e:
            raise _BadArgument(str(e)) from e
    return key, urls, anemometer


def _truth(args: argparse.Namespace, prog: str) -> tuple[TextIO | None, TruthWriter | None]:
    """The ``--truth`` file, opened, and its writer (None, None without it); a write that
    fails later is said once and stops the truth, not the simulation."""
    from sim.sitl.io_loop import TruthWriter

    if not args.truth:
        return None, None
    try:
        truth_fh = open(args.truth, "w", encoding="utf-8")  # noqa: SIM115 - the caller closes it
    except OSError as e:
        raise _BadArgument(f"--truth {args.truth}: {e.strerror or e}") from e

    def truth_failed(e: OSError) -> None:
        _say(
            f"{prog}: error: --truth {args.truth}: {e.strerror or e}; the truth stops "
            "here (the records before it are kept), the simulation runs on"
        )

    return truth_fh, TruthWriter(truth_fh, on_error=truth_failed)


def run(args: argparse.Namespace, prog: str = PROG) -> int:
    """The SITL run the parsed ``args`` ask for; the exit code. ``prog`` names the command
    in what it prints."""
    from plume_common.dataconf import ConfigError
    from sim.sitl.launch import build_runner, load_scenario

    _unwritten.clear()
    try:
        scenario = load_scenario(resources.resolve(args.scenario) if args.scenario else None)
    except ConfigError as e:
        return _error(prog, str(e))
    speed = 1.0 if args.speed is None else args.speed
    bad = _out_of_range(args, speed)
    if bad is not None:
        return _error(prog, bad)
    try:
        key, urls, anemometer = _links(args)
        truth_fh, sink = _truth(args, prog)
    except _BadArgument as e:
        return _error(prog, str(e))
    runner = None
    try:
        try:
            runner = build_runner(
                scenario,
                args.autopilot,
                urls,
                speed=speed,
                lockstep=args.lockstep,
                lead_ms=args.lockstep_lead_ms,
                idle_s=args.lockstep_idle_s,
                duration_s=args.duration,
                seed=args.seed,
                truth_sink=sink,
                signing_key=key,
                anemometer=anemometer,
            )
        except (ValueError, OSError) as e:
            return _error(prog, f"--mavlink: {e}")
        return _serve(runner, args, prog, urls, speed, sink)
    finally:
        if runner is not None:
            runner.close()
        if truth_fh:
            try:
                truth_fh.close()
            except OSError:
                pass  # the writer has the error (a failed flush leaves the rest unwritable)


def _serve(
    runner: Runner,
    args: argparse.Namespace,
    prog: str,
    urls: list[str],
    speed: float,
    sink: TruthWriter | None,
) -> int:
    """Run the built ``runner`` to its end (SIGINT/SIGTERM stop it): the port file first, the
    final record last, to the truth and, in brief, to stdout; the exit code."""
    from sim.sitl.link import LinkError

    if args.port_file:
        try:
            _write_port_file(args.port_file, runner.endpoints[0].sock.getsockname()[1])
        except OSError as e:
            return _error(prog, f"--port-file {args.port_file}: {e.strerror or e}")
    old = {s: signal.signal(s, runner.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    _say(
        f"{prog}: {args.autopilot} on {', '.join(urls)}, "
        f"{'lockstep' if args.lockstep else f'speed {speed:g}x'}, seed {args.seed}"
    )
    try:
        final = runner.run()
    except LinkError as e:
        # What was simulated up to the failure is kept, then the failure is the exit.
        if sink and e.final is not None:
            sink(e.final)
        return _error(prog, f"--mavlink: {e}", code=3)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if sink:
        sink(final)
    _say(
        json.dumps(
            {
                k: final[k]
                for k in (
                    "t_s",
                    "closest_approach_m",
                    "crossed_source_line",
                    "crossing_plume_y_m",
                    "success",
                    "failsafes",
                )
            }
        ),
        "stdout",
    )
    if sink is not None and sink.error is not None:
        return _error(prog, f"--truth {args.truth}: incomplete, {sink.records} records written", code=3)
    return 3 if _unwritten else 0
