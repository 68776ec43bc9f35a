"""Commands and their acknowledgements; mode changes and who is in control.

Autopilot differences hidden here:
* take-off: PX4 arm, then NAV_TAKEOFF with an AMSL altitude; ArduPilot GUIDED, arm, then
  NAV_TAKEOFF with a relative altitude;
* offboard: PX4 needs the setpoint stream running before OFFBOARD is accepted;
  ArduPilot GUIDED accepts velocity setpoints at once.

Waits are in vehicle time, with a host-time backstop so a frozen link cannot hang the pilot.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from plume_pilot.vehicle.base import Autopilot, CommandRejected, LinkLost, Mode
from plume_pilot.vehicle.mavlink.clock import HostClock, VehicleClock
from plume_pilot.vehicle.mavlink.decode import COPTER_MODES, PX4_MODES, VehicleState, mavlink, missing_streams
from plume_pilot.vehicle.mavlink.link import Link
from plume_pilot.vehicle.mavlink.stream import SetpointStream

_RESULTS = {
    getattr(mavlink, n): n[len("MAV_RESULT_") :]
    for n in dir(mavlink)
    if n.startswith("MAV_RESULT_") and not n.endswith("ENUM_END")
}
_ACK_TIMEOUT_S = 1.5  # vehicle time per attempt
_ACK_WALL_BACKSTOP_S = 5.0  # a frozen link must not hang the pilot


class Commander:
    """Sends commands and waits for their acks and their effect. ``cond`` is the backend's
    state condition (notified on every received message)."""

    def __init__(
        self,
        *,
        link: Link,
        state: VehicleState,
        vclock: VehicleClock,
        host: HostClock,
        cond: threading.Condition,
        closed: threading.Event,
        stream: SetpointStream,
        link_ok: Callable[[], bool],
        wait_step: Callable[[float], object] | None = None,
    ) -> None:
        self.link, self.state, self.vclock, self.host = link, state, vclock, host
        self.cond, self.closed, self.stream = cond, closed, stream
        self._link_ok = link_ok
        # One wait for news, under ``cond``: by default for the receiver thread's next
        # message; in lockstep the backend applies the next message itself.
        self.wait_step = wait_step or self.cond.wait
        self.in_control = False
        self.mode_request: tuple[Mode, float] | None = None
        self.command_latency: list[dict] = []
        self.external_mode_change: tuple[float, str] | None = None

    # ------------------------------------------------------------------ control
    def on_heartbeat(self, mono: float) -> None:
        """After a heartbeat was decoded (under ``cond``): a mode asked for has arrived, or
        somebody else took control."""
        mode, name = self.state.mode, self.state.mode_name
        req = self.mode_request
        if req is not None and mode is req[0]:
            self.mode_request = None
        if self.in_control and mode is not Mode.OFFBOARD and self.mode_request is None:
            # Someone else (RC pilot, GCS, the autopilot's failsafe) took control: stop
            # streaming at once, never fight for it.
            self.in_control = False
            self.stream.streaming = False
            self.external_mode_change = (self.vclock.now(mono), name)

    def stop_commanding(self) -> None:
        with self.cond:
            self.stream.streaming = False
            self.in_control = False
            self.mode_request = None

    # ------------------------------------------------------------------ commands
    def _send_command(self, command: int, confirmation: int, *p: float) -> None:
        self.link.send(
            self.link.mav.command_long_send,
            self.state.target_system,
            self.state.target_component,
            command,
            confirmation,
            *p,
        )

    def command(self, name: str, command: int, *params: float, retries: int = 2) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            with self.cond:
                self.state.acks.pop(command, None)
                vt0, w0 = self.vclock.now(), self.host.monotonic()
            self._send_command(command, attempt, *p)
            with self.cond:
                while True:
                    ack = self.state.acks.get(command)
                    if ack is not None and ack[0] != mavlink.MAV_RESULT_IN_PROGRESS:
                        break
                    if (
                        self.vclock.now() - vt0 > _ACK_TIMEOUT_S
                        or self.host.monotonic() - w0 > _ACK_WALL_BACKSTOP_S
                        or self.closed.is_set()
                    ):
                        ack = None
                        break
                    self.wait_step(0.01)
                vt1 = self.vclock.now()
            if ack is None:
                continue
            self.command_latency.append({"command": name, "wall_s": ack[1] - w0, "vehicle_s": vt1 - vt0})
            if ack[0] == mavlink.MAV_RESULT_ACCEPTED:
                return
            raise CommandRejected(name, _RESULTS.get(ack[0], str(ack[0])))
        if self._link_ok():
            raise CommandRejected(name, "TIMEOUT")
        raise LinkLost(f"{name}: no acknowledgement, link lost")

    def request_missing_streams(self) -> None:
        for msg_id, rate_hz in missing_streams(self.state):
            self.request_interval(msg_id, rate_hz)

    def request_interval(self, msg_id: int, rate_hz: float) -> None:
        self._send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)

    # ------------------------------------------------------------------ modes
    def _wait_vehicle(self, done: Callable[[], bool], vehicle_s: float, backstop_s: float) -> None:
        """Wait (under ``cond``) until ``done()``, ``vehicle_s`` of vehicle time or
        ``backstop_s`` of host time."""
        t0, w0 = self.vclock.now(), self.host.monotonic()
        while not done() and self.vclock.now() - t0 < vehicle_s and self.host.monotonic() - w0 < backstop_s:
            self.wait_step(0.01)

    def set_mode(self, mode: Mode, confirm_s: float = 2.0) -> None:
        with self.cond:
            self.mode_request = (mode, self.vclock.now())
        try:
            if self.state.autopilot is Autopilot.PX4:
                main, sub = PX4_MODES[mode]
                self.command(
                    f"set mode {mode.value}",
                    mavlink.MAV_CMD_DO_SET_MODE,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    main,
                    sub,
                )
            else:
                self.command(
                    f"set mode {mode.value}",
                    mavlink.MAV_CMD_DO_SET_MODE,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    COPTER_MODES[mode],
                )
        except Exception:
            with self.cond:
                self.mode_request = None
            raise
        self.confirm_mode(mode, confirm_s)

    def confirm_mode(self, mode: Mode, confirm_s: float = 2.0) -> None:
        # Wait for the heartbeat to show it (vehicle time), so a later different mode is
        # somebody else's doing.
        with self.cond:
            self._wait_vehicle(lambda: self.state.mode is mode, confirm_s, _ACK_WALL_BACKSTOP_S)
            self.mode_request = None
            if self.state.mode is not mode:
                raise CommandRejected(
                    f"set mode {mode.value}", f"accepted but mode is {self.state.mode_name}"
                )

    def arm(self) -> None:
        if self.state.autopilot is Autopilot.ARDUPILOT and self.state.mode is not Mode.OFFBOARD:
            self.set_mode(Mode.OFFBOARD)  # ArduPilot takes off from GUIDED
        self.command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=0)
        # The heartbeat (1 Hz) is the source of truth for the armed flag: wait for it.
        with self.cond:
            self._wait_vehicle(lambda: self.state.armed, 2.5, _ACK_WALL_BACKSTOP_S)
            if not self.state.armed:
                raise CommandRejected("arm", "accepted but the vehicle does not report armed")

    def takeoff(self, altitude_m: float) -> None:
        nan = float("nan")
        if self.state.autopilot is Autopilot.PX4:
            with self.cond:
                home = self.state.home_amsl_m
                if home is None and self.state.amsl_m is not None and self.state.rel_alt_m is not None:
                    home = self.state.amsl_m - self.state.rel_alt_m
            if home is None:
                raise CommandRejected("takeoff", "home altitude unknown (no HOME_POSITION)")
            self.command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, nan, nan, nan, home + altitude_m)
        else:
            self.command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    def start_offboard(self) -> None:
        self.stream.start_session()
        if self.state.autopilot is Autopilot.PX4 and self.state.mode is not Mode.OFFBOARD:
            # PX4 refuses OFFBOARD until setpoints arrive at > 2 Hz: stream ~0.5 s first.
            with self.cond:
                self._wait_vehicle(lambda: False, 0.5, 2.0)
        try:
            if self.state.mode is not Mode.OFFBOARD:
                self.set_mode(Mode.OFFBOARD)
        except Exception:
            self.stop_commanding()
            raise
        with self.cond:
            self.in_control = True
            self.external_mode_change = None

    def hold(self) -> None:
        with self.cond:
            self.in_control = False
        try:
            self.set_mode(Mode.HOLD)
        finally:
            self.stop_commanding()

    def _nav_command(self, name: str, mode: Mode, command: int, *params: float) -> None:
        with self.cond:
            self.in_control = False
            self.mode_request = (mode, self.vclock.now())
        try:
            self.command(name, command, *params)
            self.confirm_mode(mode)
        finally:
            self.stop_commanding()

    def land(self) -> None:
        nan = float("nan")
        self._nav_command("land", Mode.LAND, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    def return_to_launch(self) -> None:
        self._nav_command("rtl", Mode.RTL, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
