"""``plume-pilot sitl``: the bundled SITL autopilot (sim.sitl) on MAVLink/UDP.

Loads the scenario YAML strictly (``plume_pilot.dataconf``) into ``sim.sitl.Scenario``,
builds the ``Autopilot`` core and runs it with ``sim.sitl.runner.Runner``. Also provides
``bench_sitl`` for ``plume-pilot bench``: the real-time factor sustained with one client
streaming setpoints at 20 Hz of sim time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plume_pilot.dataconf import ConfigError, load

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "missions" / "sitl" / "default.yaml"
DEFAULT_URL = "udpout:127.0.0.1:14540"


def load_scenario(path: str | Path | None):
    """The scenario at ``path`` (or the bundled default, or built-in defaults)."""
    from sim.sitl.scenario import Scenario

    if path is None:
        if DEFAULT_SCENARIO.exists():
            return load(Scenario, DEFAULT_SCENARIO)
        return Scenario()
    return load(Scenario, path)


def parse_signing_key(text: str) -> bytes:
    """64 hex digits are the raw 32-byte key; anything else is a passphrase (SHA-256)."""
    from sim.sitl.link import key_from_passphrase

    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    if not t:
        raise ValueError("--signing-key: empty key")
    return key_from_passphrase(t)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl", help="run the simulated autopilot + odour sensor (MAVLink 2)",
        description="Software-in-the-loop autopilot (PX4 or ArduPilot flavour) flying in the "
                    "puff plume and wind model of sim/. Exits 0 at --duration or on SIGINT/SIGTERM.")
    p.add_argument("--scenario", default=None, help=f"scenario YAML (default {DEFAULT_SCENARIO})")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--mavlink", action="append", metavar="URL",
                   help=f"udpout:HOST:PORT or udpin:HOST:PORT; repeatable (default {DEFAULT_URL})")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--speed", type=float, default=None, help="sim time = SPEED x wall time (default 1)")
    g.add_argument("--lockstep", action="store_true",
                   help="advance sim time only as fast as the client echoes vehicle time")
    p.add_argument("--lockstep-lead-ms", type=int, default=100, metavar="MS",
                   help="lockstep: how far sim time may run ahead of the newest echoed vehicle time, "
                        "and the delay at which client messages are applied (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S sim seconds")
    p.add_argument("--truth", default=None, metavar="FILE", help="write ground truth as JSON lines")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (key = SHA-256)")
    p.set_defaults(func=run_sitl)


def run_sitl(args: argparse.Namespace) -> int:
    from sim.sitl.autopilot import Autopilot
    from sim.sitl.runner import Runner, TruthWriter

    try:
        scenario = load_scenario(args.scenario)
    except ConfigError as e:
        print(f"plume-pilot sitl: error: {e}", file=sys.stderr)
        return 2
    speed = 1.0 if args.speed is None else args.speed
    if not (math.isfinite(speed) and speed > 0):
        print(f"plume-pilot sitl: error: --speed must be > 0, got {speed}", file=sys.stderr)
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"plume-pilot sitl: error: --duration must be > 0, got {args.duration}", file=sys.stderr)
        return 2
    if args.seed < 0:  # numpy's SeedSequence takes non-negative integers only
        print(f"plume-pilot sitl: error: --seed must be >= 0, got {args.seed}", file=sys.stderr)
        return 2
    if not 10 <= args.lockstep_lead_ms <= 10_000:
        print(f"plume-pilot sitl: error: --lockstep-lead-ms must be in [10, 10000], got "
              f"{args.lockstep_lead_ms}", file=sys.stderr)
        return 2
    key = None
    if args.signing_key is not None:
        try:
            key = parse_signing_key(args.signing_key)
        except ValueError as e:
            print(f"plume-pilot sitl: error: {e}", file=sys.stderr)
            return 2
    urls = args.mavlink or [DEFAULT_URL]
    truth_fh = None
    if args.truth:
        try:
            truth_fh = open(args.truth, "w", encoding="utf-8")  # noqa: SIM115 - closed in finally
        except OSError as e:
            print(f"plume-pilot sitl: error: --truth {args.truth}: {e.strerror or e}", file=sys.stderr)
            return 2
    sink = TruthWriter(truth_fh) if truth_fh else None
    runner = None
    try:
        ap = Autopilot(scenario, args.autopilot, seed=args.seed, truth_sink=sink,
                       lockstep_timesync=args.lockstep)
        try:
            runner = Runner(ap, urls, speed=speed, lockstep=args.lockstep, duration_s=args.duration,
                            signing_key=key, lead_ms=args.lockstep_lead_ms)
        except (ValueError, OSError) as e:
            print(f"plume-pilot sitl: error: --mavlink: {e}", file=sys.stderr)
            return 2
        old = {s: signal.signal(s, runner.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        print(f"plume-pilot sitl: {args.autopilot} on {', '.join(urls)}, "
              f"{'lockstep' if args.lockstep else f'speed {speed:g}x'}, seed {args.seed}",
              file=sys.stderr, flush=True)
        try:
            final = runner.run()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        if sink:
            sink(final)
        print(json.dumps({k: final[k] for k in ("t_s", "closest_approach_m", "crossed_source_line",
                                                "crossing_plume_y_m", "success", "failsafes")}),
              flush=True)
        return 0
    finally:
        if runner is not None:
            runner.close()
        if truth_fh:
            truth_fh.close()


# ---------------------------------------------------------------------------- benchmark
def bench_sitl(speed: float = 20.0, duration_s: float = 60.0, autopilot: str = "px4") -> dict:
    """Run ``plume-pilot sitl --speed SPEED --duration DURATION_S`` in a subprocess with one
    pymavlink client that arms, enters offboard/guided and streams a velocity setpoint every
    50 ms of *vehicle* time. Returns the achieved real-time factor (sim s / wall s) and
    the traffic. Kept up means the factor is within 5 % of ``speed``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tmp = tempfile.NamedTemporaryFile(suffix=".jsonl", delete=False)
    tmp.close()
    try:  # the socket and the truth file go on every path (a failed start, an error)
        sock.bind(("127.0.0.1", 0))
        return _bench_sitl(sock, tmp.name, speed, duration_s, autopilot)
    finally:
        sock.close()
        os.unlink(tmp.name)


def _bench_sitl(sock: socket.socket, truth_path: str, speed: float, duration_s: float,
                autopilot: str) -> dict:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "plume_pilot.cli", "sitl", "--autopilot", autopilot,
           "--speed", str(speed), "--duration", str(duration_s), "--mavlink",
           f"udpout:127.0.0.1:{port}", "--truth", truth_path]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t_start = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parser = mavlink.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    enc = mavlink.MAVLink(None, 255, 190)
    peer = None
    t_first = None
    vehicle_ms = 0
    next_sp_ms = 0
    n_rx = n_sp = 0
    armed = False
    mode_sent_ms = arm_sent_ms = -10_000
    px4 = autopilot == "px4"

    def send(m) -> None:
        if peer is not None:
            sock.sendto(m.pack(enc), peer)

    try:
        while proc.poll() is None and time.monotonic() - t_start < duration_s / speed * 3 + 30:
            r, _, _ = select.select([sock], [], [], 0.05)
            if not r:
                continue
            data, peer = sock.recvfrom(65535)
            if t_first is None:
                t_first = time.monotonic()
            for m in parser.parse_buffer(data) or []:
                n_rx += 1
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None and m.get_type() != "BAD_DATA":
                    vehicle_ms = max(vehicle_ms, tb)
                if m.get_type() == "HEARTBEAT":
                    armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if vehicle_ms >= next_sp_ms:
                next_sp_ms = vehicle_ms - vehicle_ms % 50 + 50
                send(enc.set_position_target_local_ned_encode(
                    vehicle_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0,
                    0.5, 0.2, -0.3, 0, 0, 0, 0, 0))
                n_sp += 1
                if vehicle_ms > 2500 and not armed and vehicle_ms - arm_sent_ms > 1000:
                    arm_sent_ms = vehicle_ms
                    if not px4:
                        send(enc.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0,
                                                     0))
                    send(enc.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                                 0, 0))
                if armed and px4 and vehicle_ms - mode_sent_ms > 2000:
                    mode_sent_ms = vehicle_ms
                    send(enc.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=30)
        t_end = time.monotonic()
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    finally:
        if proc.returncode is None:
            proc.kill()
            proc.wait()
    final = {}
    with open(truth_path, encoding="utf-8") as fh:
        for line in fh:
            rec = json.loads(line)
            if rec.get("type") == "final":
                final = rec
    link = final.get("link", {})
    sim_s = float(final.get("t_s", 0.0))
    wall_s = float(link.get("wall_s", 0.0)) or ((t_end - t_first) if t_first else float("nan"))
    rtf = sim_s / wall_s if wall_s > 0 else float("nan")
    cpu_s = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    rx_sp = final.get("counters", {}).get("rx_setpoint", 0)
    return {
        "autopilot": autopilot,
        "speed_requested": speed,
        "sim_s": sim_s,
        "wall_s": wall_s,
        "real_time_factor": rtf,
        "kept_up": bool(rtf >= 0.95 * speed),
        "sitl_cpu_s": cpu_s,
        "sitl_cpu_fraction": cpu_s / wall_s if wall_s > 0 else float("nan"),
        "setpoints_sent": n_sp,
        "setpoints_received": rx_sp,
        "setpoint_rate_sim_hz": rx_sp / sim_s if sim_s > 0 else float("nan"),
        "messages_received_by_client": n_rx,
        "sitl_overruns": link.get("overruns"),
        "mode": final.get("mode"),
        "exit_code": proc.returncode,
    }
