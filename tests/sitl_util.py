"""Helpers for the SITL tests: an in-process harness around the stepped core, and a
pymavlink UDP client for a SITL subprocess. Nothing here sleeps on the wall clock to wait
for the simulator: waits are on conditions, with timeouts."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl import Scenario, SitlAutopilot, VehicleParams
from sim.sitl.link import Codec, Packer

REPO = Path(__file__).resolve().parent.parent
VEL_ONLY = 0b110111000111  # ignore position, acceleration, yaw, yaw rate
NAN = float("nan")


def scenario(**changes) -> Scenario:
    """A small test world: source at 2 m, vehicle 20 m downwind (wind from the west)."""
    from sim.config import WorldConfig
    from sim.plume import PlumeParams
    from sim.wind import WindParams

    base = Scenario(
        world=WorldConfig(wind=WindParams(), plume=PlumeParams(source_height_m=2.0)),
        source_ned_m=[0.0, 0.0, -2.0],
        vehicle_start_ned_m=[0.0, 20.0, 0.0],
        # MIS_TAKEOFF_ALT as missions/sitl/default.yaml has it: PX4 raises a lower take-off
        # altitude to it, and the tests take off to 2 m.
        vehicle=VehicleParams(takeoff_alt_m=2.0),
    )
    return dataclasses.replace(base, **changes)


class Harness:
    """Drive an ``SitlAutopilot`` in process, as a client would, in exact sim time."""

    def __init__(self, sc: Scenario | None = None, flavour: str = "px4", seed: int = 0) -> None:
        self.truth: list[dict] = []
        self.ap = SitlAutopilot(sc or scenario(), flavour, seed=seed, truth_sink=self.truth.append)
        self.cli = mavlink.MAVLink(None, 255, 190)
        self.rx: list = []  # (t_s, msg)
        self.stream: tuple[float, float, float] | None = None
        self.stream_period_s = 0.05
        self._next_sp_us = 0

    def send(self, msg) -> None:
        self.ap.handle(msg)
        self._collect()

    def _collect(self) -> None:
        t = self.ap.t_s
        self.rx.extend((t, m) for m in self.ap.take_outbox())

    def run(self, seconds: float) -> None:
        n = int(round(seconds / self.ap.scenario.step_s))
        for _ in range(n):
            if self.stream is not None and self.ap.t_us >= self._next_sp_us:
                self._next_sp_us = self.ap.t_us + int(round(self.stream_period_s * 1e6))
                self.send(self.setpoint_msg(*self.stream))
            self.ap.step()
            self._collect()

    def run_until(self, pred, max_s: float) -> bool:
        n = int(round(max_s / self.ap.scenario.step_s))
        for _ in range(n):
            if pred():
                return True
            self.run(self.ap.scenario.step_s)
        return pred()

    def setpoint_msg(
        self,
        vn: float,
        ve: float,
        vd: float,
        mask: int = VEL_ONLY,
        frame: int = mavlink.MAV_FRAME_LOCAL_NED,
        pos=(0.0, 0.0, 0.0),
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ):
        return self.cli.set_position_target_local_ned_encode(
            self.ap.time_boot_ms,
            1,
            1,
            frame,
            mask,
            pos[0],
            pos[1],
            pos[2],
            vn,
            ve,
            vd,
            0,
            0,
            0,
            yaw,
            yaw_rate,
        )

    def command(self, cmd: int, *params: float, target: int = 1):
        p = list(params) + [0.0] * (7 - len(params))
        n0 = len(self.rx)
        self.send(self.cli.command_long_encode(target, 1, cmd, 0, *p))
        acks = [m for _, m in self.rx[n0:] if m.get_type() == "COMMAND_ACK" and m.command == cmd]
        return acks[-1].result if acks else None

    def messages(self, mtype: str, since_s: float = -1.0) -> list:
        return [(t, m) for t, m in self.rx if m.get_type() == mtype and t >= since_s]

    def events(self, name: str) -> list[dict]:
        return [r for r in self.truth if r.get("type") == "event" and r["event"] == name]

    # -- flight recipes ---------------------------------------------------------------
    def arm_and_takeoff(self, alt_m: float = 2.0) -> None:
        ap = self.ap
        self.run(ap.scenario.vehicle.prearm_delay_s + 0.05)
        if ap.flavour == "px4":
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert (
                self.command(
                    mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, ap.scenario.home.alt_m + alt_m
                )
                == mavlink.MAV_RESULT_ACCEPTED
            )
        else:
            assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink.MAV_RESULT_ACCEPTED
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert (
                self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
                == mavlink.MAV_RESULT_ACCEPTED
            )
        assert self.run_until(lambda: abs(-ap.pos[2] - alt_m) < 0.15, 20.0)
        self.run(1.0)

    def start_offboard(self, vel=(0.0, 0.0, 0.0)) -> None:
        self.stream = vel
        self.run(0.5)
        if self.ap.flavour == "px4":
            assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED


def free_udp_port() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def free_udp_port_number() -> int:
    """A loopback UDP port free now, for a process that binds it itself."""
    with free_udp_port() as s:
        return s.getsockname()[1]


@contextmanager
def pymavlink_to_sitl(autopilot: str, speed: float = 3.0) -> Iterator[tuple[object, subprocess.Popen]]:
    """A SITL subprocess (``--autopilot``, ``--speed``) sending to a pymavlink ``udpin``
    client on a free loopback port, its first heartbeat heard; both stopped on exit."""
    from pymavlink import mavutil

    port = free_udp_port_number()  # the client binds it (udpin); the SITL sends to it
    master = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    args = ("--autopilot", autopilot, "--speed", f"{speed:g}", "--mavlink", f"udpout:127.0.0.1:{port}")
    proc = subprocess.Popen(sitl_cmd(*args), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert master.wait_heartbeat(timeout=20) is not None
        yield master, proc
    finally:
        master.close()
        stop_process(proc)


def write_scenario(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def sitl_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "plume_pilot.cli", "sitl", *args]


def bad_scenario_stderr(path: Path) -> str:
    """``plume-pilot sitl --scenario path`` refused as bad input: exit 2, naming the file,
    no traceback. Its stderr, for the test to check the key and the reason."""
    p = subprocess.run(
        sitl_cmd("--scenario", str(path), "--duration", "1"),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2, p.stderr
    assert str(path) in p.stderr and "Traceback" not in p.stderr
    return p.stderr


def fly_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "plume_pilot.cli", "fly", *args]


def start_fly(*args: str) -> subprocess.Popen:
    """``plume-pilot fly`` with ``args``, unbuffered, from the repository's root, its stdout
    and stderr piped as text."""
    return subprocess.Popen(
        fly_cmd(*args),
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def signal_once_offboard(proc: subprocess.Popen, sig: int) -> tuple[str, str]:
    """Read a :func:`start_fly` pilot's status lines until it flies offboard, send it
    ``sig`` and wait for its end: its stdout and its whole stderr."""
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if "offboard control" in line:
            break
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return out, "".join(lines) + err


def wait_until(
    cond: Callable[[], bool],
    what: str,
    timeout_s: float,
    proc: subprocess.Popen | None = None,
    poll_s: float = 0.05,
) -> None:
    """Until ``cond()`` (a condition outside this process, polled every ``poll_s``); an
    AssertionError naming ``what`` after ``timeout_s``, or as soon as ``proc`` exits (with
    its stderr, if piped)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr is not None else ""
            raise AssertionError(f"the process exited ({proc.returncode}) before {what}: {err}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(poll_s)


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    """SIGTERM, then SIGKILL if it has not ended in ``timeout_s``: never leave it running."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class UdpClient:
    """A pymavlink client bound on a free loopback port; the SITL subprocess udpouts to it."""

    def __init__(self, signing_key: bytes | None = None, sysid: int = 255, compid: int = 190) -> None:
        self.sock = free_udp_port()
        # Room for a few seconds of telemetry at high speed while the test is busy elsewhere.
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.port = self.sock.getsockname()[1]
        self.codec = Codec(signing_key)
        self.packer = Packer(sysid, compid, signing_key)
        self.peer = None
        self.vehicle_ms = 0
        self.last: dict[str, object] = {}
        self.log: list = []  # (vehicle_ms, msg)
        self.stream: tuple[float, float, float] | None = None
        self._next_sp_ms = 0
        self.sent_setpoints: list[int] = []  # vehicle ms of each setpoint sent
        self.on_setpoint = None
        self.proc: subprocess.Popen | None = None
        self.stderr_path: Path | None = None

    def start(self, *args: str, tmp_path: Path) -> subprocess.Popen:
        self.stderr_path = tmp_path / f"sitl_{self.port}.err"
        with open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen(
                sitl_cmd("--mavlink", f"udpout:127.0.0.1:{self.port}", *args),
                cwd=REPO,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        return self.proc

    def close(self) -> None:
        try:
            if self.proc is not None and self.proc.poll() is None:
                stop_process(self.proc, 10.0)
        finally:
            if self.proc is not None and self.proc.stdout:
                self.proc.stdout.close()
            self.sock.close()

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(self.packer.pack(msg), self.peer)

    def pump(self, timeout_s: float = 0.05) -> None:
        """Receive what is waiting; stream setpoints at 20 Hz of vehicle time.

        Messages are processed one at a time and a setpoint goes out as soon as vehicle time
        crosses the next 50 ms boundary, echoing that time: what the client sends, and when
        in vehicle time, depends only on what it has received (lockstep determinism).
        ``on_setpoint(t_ms)`` is called right after each setpoint is sent.
        """
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        while r:
            data, self.peer = self.sock.recvfrom(65535)
            for m in self.codec.feed(data):
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None:
                    self.vehicle_ms = max(self.vehicle_ms, tb)
                self.last[m.get_type()] = m
                self.log.append((self.vehicle_ms, m))
                if self.stream is not None and self.vehicle_ms >= self._next_sp_ms:
                    self._next_sp_ms = self.vehicle_ms - self.vehicle_ms % 50 + 50
                    self.send(self.setpoint(*self.stream))
                    self.sent_setpoints.append(self.vehicle_ms)
                    if self.on_setpoint is not None:
                        self.on_setpoint(self.vehicle_ms)
            r, _, _ = select.select([self.sock], [], [], 0)

    def setpoint(self, vn: float, ve: float, vd: float):
        return self.packer.mav.set_position_target_local_ned_encode(
            self.vehicle_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0
        )

    def wait(self, pred, timeout_s: float = 20.0, what: str = "condition") -> None:
        t0 = time.monotonic()
        while not pred():
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(
                    f"SITL exited ({self.proc.returncode}) while waiting for {what}: "
                    f"{self.stderr_path.read_text() if self.stderr_path else ''}"
                )
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"timed out waiting for {what} (vehicle t={self.vehicle_ms} ms)")
            self.pump()

    def wait_vehicle_s(self, t_s: float, timeout_s: float = 30.0) -> None:
        self.wait(lambda: self.vehicle_ms >= t_s * 1000, timeout_s, f"vehicle time {t_s}")

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        n0 = len(self.log)
        self.send(self.packer.mav.command_long_encode(1, 1, cmd, 0, *p))
        box = {}

        def acked() -> bool:
            for _, m in self.log[n0:]:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    box["r"] = m.result
                    return True
            return False

        self.wait(acked, timeout_s, f"ACK of command {cmd}")
        return box["r"]

    def heartbeat_mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else hb.custom_mode

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def position(self):
        return self.last.get("LOCAL_POSITION_NED")

    def connect(self, timeout_s: float = 20.0) -> None:
        self.wait(lambda: "HEARTBEAT" in self.last, timeout_s, "first HEARTBEAT")


def read_truth(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


def procs_mentioning(text: str) -> list[int]:
    """Live processes whose command line mentions ``text`` (a test's directory: what it started)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmd and state != "Z":
            found.append(int(d.name))
    return found


def ev(events: list[dict], name: str, **match) -> list[dict]:
    """The truth's events called ``name`` whose fields equal ``match``."""
    return [e for e in events if e["event"] == name and all(e.get(k) == v for k, v in match.items())]


def assert_resumed_after_link_drop(events: list[dict], rows: list[dict], autopilot: str) -> None:
    """The scenario's link drop (12-17 s): the autopilot's own failsafe acted during it (PX4
    Hold after COM_OF_LOSS_T, then offboard taken back; ArduPilot's GUIDED timeout), and the
    pilot searched again afterwards (trajectory rows after 20 s)."""
    if autopilot == "px4":
        assert ev(events, "offboard_loss_failsafe")
        back = [e for e in ev(events, "mode_change", to="OFFBOARD", cause="command") if e["t_s"] > 17.0]
        assert back, "did not resume offboard after the link came back"
    else:
        assert ev(events, "guided_timeout")
    assert [r for r in rows if float(r["t_s"]) > 20.0 and r["phase"] == "SEARCH"]
