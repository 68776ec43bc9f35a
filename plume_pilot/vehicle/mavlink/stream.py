"""The setpoint stream, on *vehicle* time.

The stream thread sends the current velocity setpoint at ``rate_hz`` of vehicle time (the
newest ``time_boot_ms`` seen, extrapolated between messages with the measured ratio of
vehicle to host time), so a SITL running 20x faster than real time still gets >= 10
setpoints per vehicle second; every setpoint is stamped with the newest vehicle time seen.
It also sends the pilot's 1 Hz (vehicle time) heartbeat.

In lockstep there is no stream thread: :meth:`SetpointStream.tick_vehicle_time` is called
after each message the pilot applies and sends when vehicle time enters a new period, so
what is sent, and when in vehicle time, depends only on the messages and the commands.

``rate_hz`` is a schedule, not the rate measured (:func:`stream_stats`): free-running, the
second trigger of :meth:`SetpointStream.send_if_due` may send early, so the mean is above
it when telemetry is coarse (27.9 Hz for 25 Hz against the bundled SITL at 1x); in lockstep
at most one setpoint goes out per period, and only when vehicle time advances (20 Hz when
telemetry ticks every 50 ms, as the bundled SITL's does).
"""

from __future__ import annotations

import math
import threading

from plume_pilot.vehicle.mavlink.clock import HostClock, VehicleClock
from plume_pilot.vehicle.mavlink.decode import VehicleState, mavlink
from plume_pilot.vehicle.mavlink.link import GuardedLoop, Link

# Velocity-only setpoint: ignore position, acceleration, yaw, yaw rate.
VELOCITY_ONLY_MASK = 0b0000_1101_1100_0111


class SetpointStream(GuardedLoop):
    """Owns the setpoint and the stream thread. ``lock`` is the backend's state lock."""

    def __init__(
        self,
        *,
        rate_hz: float,
        link: Link,
        state: VehicleState,
        vclock: VehicleClock,
        host: HostClock,
        lock: threading.RLock,
        closed: threading.Event,
    ) -> None:
        super().__init__("setpoint-stream", closed)
        self.rate_hz = rate_hz
        self.link, self.state, self.vclock, self.host = link, state, vclock, host
        self.lock = lock
        self.streaming = False
        self.setpoint = (0.0, 0.0, 0.0)
        self.last_sp_mono = -math.inf
        self.last_sp_stamp = -math.inf
        # Vehicle times of the setpoints sent, one list per continuous stream session.
        self.sessions: list[list[float]] = []
        # Lockstep: the vehicle-time periods (setpoint, heartbeat) last sent in.
        self._sp_slot = -math.inf
        self._hb_slot = -math.inf

    def set(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        with self.lock:
            self.setpoint = (float(north_m_s), float(east_m_s), float(down_m_s))

    def start_session(self) -> None:
        with self.lock:
            if not self.streaming:
                self.streaming = True
                self.sessions.append([])

    def stop(self) -> None:
        with self.lock:
            self.streaming = False

    def send_if_due(self, mono: float, from_rx: bool) -> None:
        """Send the current setpoint if one is due. Two triggers, both in vehicle time:
        (1) the host time since the last send scaled by the measured vehicle/host ratio
        (monotonic, so a backlog of old telemetry cannot pause the stream); (2) from the
        receiver, the newest vehicle time seen has advanced a period past the last stamp
        sent (exact even when the ratio estimate lags a change of simulation speed)."""
        period = 1.0 / self.rate_hz
        with self.lock:
            if not self.streaming:
                return
            t_seen = self.vclock.t_s or 0.0
            by_wall = (mono - self.last_sp_mono) * self.vclock.ratio >= period
            since_wall = (mono - self.last_sp_mono) * self.vclock.ratio
            # (the half-period floor stops the two triggers doubling the rate)
            by_vt = from_rx and t_seen - self.last_sp_stamp >= period and since_wall >= 0.5 * period
            if not (by_wall or by_vt):
                return
            self.last_sp_mono, self.last_sp_stamp = mono, t_seen
            sp = self.setpoint
            if self.sessions:
                self.sessions[-1].append(self.vclock.now(mono))
            target = (self.state.target_system, self.state.target_component)
        self._send_setpoint(t_seen, target, sp)

    def tick_vehicle_time(self, t_s: float) -> None:
        """Lockstep: the pilot has consumed vehicle time ``t_s``; send the setpoint (stamped
        ``t_s``) if it entered a new setpoint period, and the heartbeat on a new second."""
        with self.lock:
            slot = math.floor(t_s * self.rate_hz + 1e-9)
            send_sp = self.streaming and slot > self._sp_slot
            if send_sp:
                self._sp_slot = slot
                self.last_sp_stamp = t_s
                if self.sessions:
                    self.sessions[-1].append(t_s)
            sp = self.setpoint
            target = (self.state.target_system, self.state.target_component)
            send_hb = math.floor(t_s + 1e-9) > self._hb_slot
            if send_hb:
                self._hb_slot = math.floor(t_s + 1e-9)
        if send_hb:
            self.link.send_heartbeat()
        if send_sp:
            self._send_setpoint(t_s, target, sp)

    def _send_setpoint(self, t_s: float, target: tuple[int, int], sp: tuple[float, float, float]) -> None:
        self.link.send(
            self.link.mav.set_position_target_local_ned_send,
            int(round(t_s * 1000)) & 0xFFFFFFFF,
            target[0],
            target[1],
            mavlink.MAV_FRAME_LOCAL_NED,
            VELOCITY_ONLY_MASK,
            0,
            0,
            0,
            sp[0],
            sp[1],
            sp[2],
            0,
            0,
            0,
            0,
            0,
        )

    def _run(self) -> None:
        last_hb = -math.inf
        period = 1.0 / self.rate_hz
        while not self.closed.is_set():
            mono = self.host.monotonic()
            ratio = self.vclock.ratio
            if (mono - last_hb) * ratio >= 1.0:
                self.link.send_heartbeat()
                last_hb = mono
            self.send_if_due(mono, from_rx=False)
            due = min(
                self.last_sp_mono + period / ratio if self.streaming else math.inf, last_hb + 1.0 / ratio
            )
            self.closed.wait(min(0.02, max(0.0005, due - self.host.monotonic())))


def stream_stats(sessions: list[list[float]], command_latency: list[dict]) -> dict:
    """Setpoint rate in vehicle time over the stream sessions (mean, worst 1-s window,
    longest gap), and the command round-trip latencies (host and vehicle time)."""
    n, span, gaps, windows = 0, 0.0, [], []
    for sent in sessions:
        n += len(sent)
        if len(sent) < 2:
            continue
        span += sent[-1] - sent[0]
        gaps += [b - a for a, b in zip(sent, sent[1:], strict=False)]
        j = 0
        for i, t in enumerate(sent):
            while sent[j] < t - 1.0:
                j += 1
            if t - sent[0] >= 1.0:
                windows.append(i - j + 1)  # setpoints in the vehicle second ending here
    windows.sort()
    return {
        "setpoints_sent": n,
        "stream_vehicle_s": span,
        "mean_rate_hz": (n - len(sessions)) / span if span > 0 else float("nan"),
        "min_rate_1s_hz": windows[0] if windows else float("nan"),
        "p01_rate_1s_hz": windows[len(windows) // 100] if windows else float("nan"),
        "windows_1s": len(windows),
        "windows_below_10hz": sum(1 for w in windows if w < 10),
        "max_gap_s": max(gaps) if gaps else float("nan"),
        "commands": list(command_latency),
    }
