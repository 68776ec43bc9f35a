"""Lockstep for the MAVSDK backend: the caller's thread moves the flight on, one received
frame at a time, through the raw link's gate (:mod:`plume_pilot.vehicle.mavsdk.raw_link`).

The rule is the pymavlink backend's (:mod:`plume_pilot.vehicle.mavlink.lockstep`):

* ``wait_until(t)`` releases the held frames to libmavsdk in order, up to the whole step
  of the first vehicle time >= ``t``, and applies each one to the snapshot with the
  pymavlink backend's decoder in the caller's thread (the same bytes libmavsdk gets; its
  ``MavlinkDirect`` callback thread would apply them at a time of its own choosing);
* a TIMESYNC request is answered when it is applied, with the vehicle time consumed, so
  the SITL waits for the pilot (any TIMESYNC libmavsdk sends itself is dropped; 4.1, as
  configured here, sent none);
* the setpoint is handed to MAVSDK's ``Offboard`` when an applied frame enters a new
  period of vehicle time, and the caller waits until that frame has left before applying
  the next one, so it reaches the SITL behind the same echo every run; MAVSDK's re-sends
  at 20 Hz of wall time are dropped by the gate;
* a blocking MAVSDK call (``Action``, ``Offboard.start``) runs on a worker thread while
  the caller's thread releases frames only while libmavsdk awaits an answer to a request
  it sent (COMMAND_ACK, PARAM_VALUE), then waits for the call to end or to send its next
  request. Only if libmavsdk neither ends nor asks within :data:`QUIET_S` of host time
  does the caller release a frame blindly (``blind_releases`` counts these: from then
  on the flight depends on host timing).

What libmavsdk still does on its own wall clock, and what it changes: its heartbeat
(1 Hz of wall time; the SITL only counts it) and its own requests at discovery go out when
libmavsdk sends them, so the SITL applies them behind whatever echo it has then: they move
nothing but change the tlog and the SITL's traffic counters from run to run. Its command
retries on its wall-time timeout would repeat a command at a time host timing chose
(``tx_request_retries`` counts them; the repeat test requires none).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

from plume_pilot.vehicle.base import ConnectTimeout
from plume_pilot.vehicle.mavlink.vehicle import wait_for_lockstep_streams, wait_lockstep_step

QUIET_S = 0.5  # host s: how long a MAVSDK call may neither end nor ask before a blind release
_SEND_TIMEOUT_S = 1.0  # host s: libmavsdk's sender thread is late with a setpoint
_WALL_BACKSTOP_S = 10.0


class LockstepPump:
    """The caller's side of lockstep for a :class:`MavsdkVehicle` (``v``): applying held
    frames, answering TIMESYNC, sending the setpoint on vehicle time, and running MAVSDK's
    blocking calls without letting the SITL run ahead."""

    def __init__(self, v: Any) -> None:
        self.v = v
        self.echoed = False  # a TIMESYNC request (ts1 > 0) has been answered
        self.blind_releases = 0
        self.setpoint_send_timeouts = 0
        self._sp_slot = -1

    def connect_tail(self, timeout_s: float) -> None:
        """connect()'s end: apply frames until vehicle time, a position and the first
        TIMESYNC answer (bounded in vehicle time, as the pymavlink backend's), asking for
        what is missing; no stream thread (:meth:`_tick` sends the setpoints)."""
        v = self.v
        st, host = v.state, v.host
        wait_for_lockstep_streams(
            lambda: v.clock.t_s is not None and st.pos is not None and self.echoed,
            lambda: v.clock.t_s,
            lambda: self.echoed,
            self.apply_next,
            v._request_missing_streams,
            host.monotonic,
            timeout_s,
        )
        if st.hb_mono is None:
            raise ConnectTimeout(f"MAVSDK found an autopilot on {v.url} but no heartbeat reached the pilot")

    def apply_next(self, timeout_s: float = 0.01) -> bool:
        """Release and apply the next held frame (waiting up to ``timeout_s`` of host time
        for one), then send what its vehicle time makes due. False if none came."""
        v, link = self.v, self.v.link
        if link.inbox.peek(timeout_s) is None:
            return False
        (frame, msg), mono = link.inbox.pop()
        link.release(frame, msg)
        with v._cond:
            v.clock.stall_s = 0.0
            taken = v._take(msg, mono)
            if taken and msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                link.send_timesync(max(1, v.host.monotonic_ns()), msg.ts1)
                if msg.ts1 > 0:
                    self.echoed = True
            t = v.clock.t_s if self.echoed else None
            v._cond.notify_all()
        if t is not None:
            self._tick(t)
        return True

    def _tick(self, t_s: float) -> None:
        """The pilot has consumed vehicle time ``t_s``: the setpoint if a new period began."""
        v = self.v
        with v._cond:
            drop, v._drop_offboard = v._drop_offboard, False
            slot = int(t_s * v.setpoint_rate_hz + 1e-9)
            due = v._streaming and slot > self._sp_slot
            if due:
                self._sp_slot = slot
                if v.sessions:
                    v.sessions[-1].append(t_s)
            sp, yaw_deg = v._setpoint, v._yaw_deg
        if drop:
            v._destroy_offboard()
        if due:
            from mavsdk.plugins.offboard import VelocityNedYaw

            v.link.expect_setpoint(sp[0], sp[1], sp[2], math.radians(yaw_deg))
            try:
                v._ensure_offboard().set_velocity_ned(VelocityNedYaw(sp[0], sp[1], sp[2], yaw_deg))
            except Exception as e:  # keep flying whatever happens (a dropped link...)
                v.stream_errors += 1
                v.last_stream_error = repr(e)
                return
            if not v.link.wait_setpoint_sent(_SEND_TIMEOUT_S):
                self.setpoint_send_timeouts += 1

    def wait(self, t_s: float, timeout_s: float) -> None:
        """wait_until: apply frames until vehicle time reaches ``t_s`` and the rest of that
        step; hold the first frame stamped later. A link silent for ``timeout_s`` of host
        time ends the wait, stalled."""
        v = self.v
        wait_lockstep_step(
            t_s,
            timeout_s,
            stopped=v._closed.is_set,
            inbox=v.link.inbox,
            message_of=lambda item: item[0][1],
            state=v.state,
            clock=v.clock,
            cond=v._cond,
            apply_next=self.apply_next,
            monotonic=v.host.monotonic,
        )

    def wait_for(self, done: Callable[[], bool], vehicle_s: float) -> bool:
        """Apply frames until ``done()`` or ``vehicle_s`` of vehicle time have passed."""
        v = self.v
        t0, w0 = v.clock.now(), v.host.monotonic()
        while not done() and v.clock.now() - t0 < vehicle_s and v.host.monotonic() - w0 < _WALL_BACKSTOP_S:
            if not self.apply_next(0.02):
                with v._cond:
                    v.clock.stall_s = v.host.monotonic() - max(v.link.inbox.last_arrival_mono or w0, w0)
        return done()

    def send_request(self, send: Callable[[], object]) -> None:
        """A request handed to libmavsdk, on the wire before the next frame is applied
        (so behind a known echo); waits up to 1 s of host time for libmavsdk's thread."""
        link = self.v.link
        sent = link.requests_sent
        send()
        with link.tx_cond:
            link.tx_cond.wait_for(lambda: link.requests_sent != sent, 1.0)

    def settled(self, read: Callable[[], Any]) -> Any:
        """libmavsdk's view ``read()`` (``health``), given its thread up to 1 s of host time
        to take the frames released (its ``is_armable`` true by then, or as it is)."""
        w0 = self.v.host.monotonic()
        value = read()
        while not value.is_armable and self.v.host.monotonic() - w0 < 1.0:
            self.v._closed.wait(0.01)
            value = read()
        return value

    def call(self, fn: Callable[[], object]) -> None:
        """Run MAVSDK's blocking ``fn`` on a worker thread, releasing frames only while
        libmavsdk awaits an answer; its exception is raised here."""
        link = self.v.link
        box: dict[str, BaseException] = {}
        done = threading.Event()

        def run() -> None:
            try:
                fn()
            except BaseException as e:  # handed to the caller's thread
                box["e"] = e
            finally:
                done.set()
                with link.tx_cond:
                    link.tx_cond.notify_all()

        worker = threading.Thread(target=run, name="mavsdk-call", daemon=True)
        w0 = self.v.host.monotonic()
        worker.start()
        while not done.is_set() and self.v.host.monotonic() - w0 < _WALL_BACKSTOP_S * 3:
            with link.tx_cond:
                sent = link.requests_sent
                waiting = bool(link.awaiting) or link.tx_cond.wait_for(
                    lambda: done.is_set() or bool(link.awaiting) or link.requests_sent != sent,  # noqa: B023
                    QUIET_S,
                )
                quiet = not waiting
                waiting = bool(link.awaiting)
            if done.is_set():
                break
            if waiting:
                self.apply_next(0.02)
            elif quiet:
                self.blind_releases += 1
                self.apply_next(0.02)
        worker.join(timeout=_WALL_BACKSTOP_S)
        if "e" in box:
            raise box["e"]
