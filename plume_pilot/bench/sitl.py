"""The SITL's bench: the real-time factor the bundled SITL sustains with one client
streaming setpoints at 20 Hz of sim time (``plume-pilot bench``'s SITL section)."""

from __future__ import annotations

import json
import os
import resource
import select
import socket
import subprocess
import sys
import tempfile
import time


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


def _sitl_command(port: int, truth_path: str, speed: float, duration_s: float, autopilot: str) -> list[str]:
    """``plume-pilot sitl`` sending to the client's ``port``, its truth to ``truth_path``."""
    return [
        sys.executable,
        "-m",
        "plume_pilot.cli",
        "sitl",
        "--autopilot",
        autopilot,
        "--speed",
        str(speed),
        "--duration",
        str(duration_s),
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--truth",
        truth_path,
    ]


class _Client:
    """The bench's pilot: follows the vehicle time in what it receives, streams a velocity
    setpoint every 50 ms of it, and asks for arming and offboard/guided until granted."""

    def __init__(self, sock: socket.socket, autopilot: str) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.mavlink = mavlink
        self.sock = sock
        self.parser = mavlink.MAVLink(None, 255, 190)
        self.parser.robust_parsing = True
        self.enc = mavlink.MAVLink(None, 255, 190)
        self.peer = None
        self.vehicle_ms = 0
        self.next_sp_ms = 0
        self.n_rx = self.n_sp = 0
        self.armed = False
        self.mode_sent_ms = self.arm_sent_ms = -10_000
        self.px4 = autopilot == "px4"

    def send(self, m) -> None:
        if self.peer is not None:
            self.sock.sendto(m.pack(self.enc), self.peer)

    def receive(self, data: bytes, peer) -> None:
        """Count ``data``'s messages; the vehicle time and the armed state they carry."""
        self.peer = peer
        for m in self.parser.parse_buffer(data) or []:
            self.n_rx += 1
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None and m.get_type() != "BAD_DATA":
                self.vehicle_ms = max(self.vehicle_ms, tb)
            if m.get_type() == "HEARTBEAT":
                self.armed = bool(m.base_mode & self.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def tick(self) -> None:
        """At each 50 ms of vehicle time: a setpoint, and the arm/mode requests due."""
        mavlink, enc, vehicle_ms = self.mavlink, self.enc, self.vehicle_ms
        if vehicle_ms < self.next_sp_ms:
            return
        self.next_sp_ms = vehicle_ms - vehicle_ms % 50 + 50
        self.send(
            enc.set_position_target_local_ned_encode(
                vehicle_ms,
                1,
                1,
                mavlink.MAV_FRAME_LOCAL_NED,
                0b110111000111,
                0,
                0,
                0,
                0.5,
                0.2,
                -0.3,
                0,
                0,
                0,
                0,
                0,
            )
        )
        self.n_sp += 1
        if vehicle_ms > 2500 and not self.armed and vehicle_ms - self.arm_sent_ms > 1000:
            self.arm_sent_ms = vehicle_ms
            if not self.px4:
                self.send(enc.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
            self.send(
                enc.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
        if self.armed and self.px4 and vehicle_ms - self.mode_sent_ms > 2000:
            self.mode_sent_ms = vehicle_ms
            self.send(enc.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))


def _bench_sitl(
    sock: socket.socket, truth_path: str, speed: float, duration_s: float, autopilot: str
) -> dict:
    cmd = _sitl_command(sock.getsockname()[1], truth_path, speed, duration_s, autopilot)
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t_start = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = _Client(sock, autopilot)
    t_first = None
    try:
        while proc.poll() is None and time.monotonic() - t_start < duration_s / speed * 3 + 30:
            r, _, _ = select.select([sock], [], [], 0.05)
            if not r:
                continue
            data, peer = sock.recvfrom(65535)
            if t_first is None:
                t_first = time.monotonic()
            client.receive(data, peer)
            client.tick()
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=30)
        t_end = time.monotonic()
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    finally:
        if proc.returncode is None:
            proc.kill()
            proc.wait()
    wall_client_s = (t_end - t_first) if t_first else float("nan")
    cpu_s = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    return _figures(
        _final_record(truth_path), autopilot, speed, wall_client_s, cpu_s, client, proc.returncode
    )


def _final_record(truth_path: str) -> dict:
    """The truth file's last ``final`` record ({} if none was written)."""
    final: dict = {}
    with open(truth_path, encoding="utf-8") as fh:
        for line in fh:
            rec = json.loads(line)
            if rec.get("type") == "final":
                final = rec
    return final


def _figures(
    final: dict, autopilot: str, speed: float, wall_client_s: float, cpu_s: float, client: _Client, rc: int
) -> dict:
    """The bench's record from the SITL's final truth and what the client counted (the wall
    time is the SITL's own, else the client's from its first datagram)."""
    link = final.get("link", {})
    sim_s = float(final.get("t_s", 0.0))
    wall_s = float(link.get("wall_s", 0.0)) or wall_client_s
    rtf = sim_s / wall_s if wall_s > 0 else float("nan")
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
        "setpoints_sent": client.n_sp,
        "setpoints_received": rx_sp,
        "setpoint_rate_sim_hz": rx_sp / sim_s if sim_s > 0 else float("nan"),
        "messages_received_by_client": client.n_rx,
        "sitl_overruns": link.get("overruns"),
        "mode": final.get("mode"),
        "exit_code": rc,
    }
