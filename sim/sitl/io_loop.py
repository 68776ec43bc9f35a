"""The I/O loop (``Runner``): puts an ``SitlAutopilot`` on UDP endpoints and drives its sim clock.

Clock modes (all timing rules stay in sim time; only *how fast* sim time passes changes):

* ``speed K``: sim time = K x wall time. If the machine cannot keep up or was stalled, a
  lag of more than ``_MAX_LAG_SIM_S`` (0.1 s of sim time) is dropped (``overruns``
  counted) rather than run off in a burst. Input is polled between every step, so a
  message is stamped with the sim time of the step it arrives in.
* ``lockstep``: the client echoes the vehicle time it has seen, with
  ``SET_POSITION_TARGET_LOCAL_NED.time_boot_ms`` (the newest vehicle time it has received)
  or by answering the TIMESYNC requests the vehicle then sends at 10 Hz (``ts1`` = vehicle
  time). The start counts as an echo of time 0, and a ``udpin`` SITL starts its clock only
  once a client has been heard (before that nobody receives what it sends), so a client
  that starts late still sees the whole flight:

  - sim time never runs more than ``lead_ms`` (default 100 ms) ahead of the newest echo;
    it advances as fast as the echoes allow (before the first echo it waits at ``lead_ms``);
  - every incoming message is applied at sim time ``newest echo + lead_ms`` (the newest
    echo including the message's own), not when it happens to arrive. A client whose
    output depends only on what it has received, and that echoes the newest vehicle time
    with its setpoints, therefore sees exactly the same flight every run (tested);
    commands ride on the newest echo, so send them after a setpoint in the same pass;
  - the input is read only when the echoes hold the sim back (and until a client is
    heard): a message applied at ``echo + lead`` cannot be due before that bound;
  - if no newer echo arrives for ``idle_s`` (default ``LOCKSTEP_IDLE_S``, 1 s wall) - a client that stopped
    streaming, or a link-drop fault, or a client that never echoes - the sim advances at 1x
    until echoes resume (``lockstep_idle`` counts the steps), so a silent client cannot
    freeze it. Those stretches are not deterministic.
"""

from __future__ import annotations

import math
import select
import time
from collections import deque
from collections.abc import Callable
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.autopilot import COMPID, SYSID, SitlAutopilot
from sim.sitl.link import LinkError, Packer, UdpEndpoint
from sim.sitl.truth import truth_line

TIMESYNC_ID = mavlink.MAVLINK_MSG_ID_TIMESYNC
LOCKSTEP_LEAD_MS = 100
LOCKSTEP_IDLE_S = 1.0
# If the process was stalled (scheduler, GC) the sim falls behind its target. Catching up
# in one burst would run that much sim time with no chance for the client to answer (at 20x
# a 50 ms stall is a second of vehicle time: an offboard-loss failsafe caused by the
# simulator itself). Beyond this much sim time behind, the sim drops the lag instead.
_MAX_LAG_SIM_S = 0.1


class TruthWriter:
    """JSON lines, flushed per record (a killed run still leaves a readable file). Strict
    JSON: a NaN or infinity anywhere in a record is written as null, never a crash.

    Writing never raises: the simulation must go on for the pilot flying in it. The first
    failure (disk full) stops writing; :attr:`error` keeps it, :attr:`records` counts the
    records written whole before it, and ``on_error(error)`` (optional) is told at once."""

    def __init__(self, fh: IO[str], on_error: Callable[[OSError], None] | None = None) -> None:
        self.fh = fh
        self.on_error = on_error
        self.error: OSError | None = None
        self.records = 0

    def __call__(self, rec: dict) -> None:
        if self.error is not None:
            return
        try:
            self.fh.write(truth_line(rec))
            self.fh.flush()
        except OSError as e:
            self.error = e
            if self.on_error is not None:
                self.on_error(e)
            return
        self.records += 1


class Runner:
    def __init__(
        self,
        autopilot: SitlAutopilot,
        urls: list[str],
        speed: float = 1.0,
        lockstep: bool = False,
        duration_s: float | None = None,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
        lead_ms: int = LOCKSTEP_LEAD_MS,
        idle_s: float = LOCKSTEP_IDLE_S,
        companions: list | None = None,
    ) -> None:
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a finite number > 0, got {speed}")
        self.ap = autopilot
        self.speed = float(speed)
        self.lockstep = lockstep
        if not 10 <= lead_ms <= 10_000:
            raise ValueError(f"lockstep lead must be in [10, 10000] ms, got {lead_ms}")
        self.lead_us = int(lead_ms) * 1000
        if not (math.isfinite(idle_s) and 0 < idle_s <= 3600):
            raise ValueError(f"lockstep idle timeout must be in (0, 3600] s, got {idle_s}")
        self.idle_s = float(idle_s)
        # Lockstep: the start is an echo of time 0 (the sim waits at lead_ms for the client).
        self.newest_echo_ms: int | None = 0 if lockstep else None
        self.pending: deque = deque()  # lockstep: (apply_at_us, msg)
        self._timesync_echoes = False
        self.duration_s = duration_s
        self.clock = clock
        # Companion-port sensors (sim.sitl.anemometer): tick() after every step; closed with
        # the runner (also when an endpoint cannot be opened below).
        self.companions = list(companions or [])
        self.endpoints: list[UdpEndpoint] = []
        try:
            for u in urls:
                self.endpoints.append(UdpEndpoint(u, signing_key))
        except (OSError, ValueError):
            self.close()
            raise
        self.packer = Packer(SYSID, COMPID, signing_key)
        self.stop_requested = False
        self.counters = {"overruns": 0, "lockstep_idle": 0, "tx": 0}
        self.wall_elapsed_s = 0.0

    def request_stop(self, *_: object) -> None:
        self.stop_requested = True

    def close(self) -> None:
        for e in self.endpoints:
            e.close()
        for c in self.companions:
            c.close()

    def _step(self) -> None:
        self.ap.step()
        for c in self.companions:
            c.tick()

    def _poll(self) -> None:
        ap = self.ap
        for ep in self.endpoints:
            for m in ep.receive():
                if m.get_srcSystem() == SYSID and m.get_srcComponent() == COMPID:
                    continue  # our own traffic reflected back
                if not self.lockstep:
                    ap.handle(m)
                    continue
                assert self.newest_echo_ms is not None  # an int in lockstep
                e = ap.echo_ms(m)
                if e is not None and m.get_msgId() == TIMESYNC_ID:
                    self._timesync_echoes = True
                elif self._timesync_echoes:
                    # A client answering TIMESYNC gives exact echoes; its setpoints' time_boot_ms
                    # may be its own clock (MAVSDK stamps its own), so stop trusting those.
                    e = None
                if e is not None and e > self.newest_echo_ms:
                    self.newest_echo_ms = e
                self.pending.append((self.newest_echo_ms * 1000 + self.lead_us, m))

    def _lockstep_must_poll(self, step_us: int) -> bool:
        """Lockstep reads its input only when the echoes hold the sim back (or nobody has
        been heard yet). The same flight as reading it every step: a message waiting unread
        is applied at ``echo + lead`` with its echo at least the newest one read, so at or
        after the bound the sim is held at; it is read, in order, when the sim gets there."""
        if self.newest_echo_ms is None or not all(ep.peer is not None for ep in self.endpoints):
            return True
        return self.ap.t_us + step_us > self.newest_echo_ms * 1000 + self.lead_us

    def _apply_due(self) -> None:
        ap, q = self.ap, self.pending
        while q and q[0][0] <= ap.t_us:
            ap.handle(q.popleft()[1])

    def _flush(self) -> None:
        out = self.ap.take_outbox()
        if not out:
            return
        for m in out:
            buf = self.packer.pack(m)
            for ep in self.endpoints:
                ep.send(buf)
        self.counters["tx"] += len(out)

    def _done(self) -> bool:
        return self.stop_requested or (self.duration_s is not None and self.ap.t_s >= self.duration_s - 1e-9)

    def _wait(self, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        try:
            select.select(self.endpoints, [], [], min(timeout_s, 0.05))
        except (InterruptedError, OSError, ValueError):
            pass

    def run(self) -> dict:
        """Run until --duration or a stop request; returns the final truth record. Raises
        ``LinkError`` (URL and OS error, ``final`` attached) if a link cannot send."""
        ap = self.ap
        step_us = ap.step_us
        start = wall0 = self.clock()
        sim0_us = ap.t_us
        blocked_since: float | None = None
        idle_base_us = 0
        idle_reported = False  # the current stretch without echoes has its truth event
        try:
            while not self._done():
                now = self.clock()
                if not self.lockstep or self._lockstep_must_poll(step_us):
                    self._poll()
                if self.lockstep:
                    if not any(ep.peer is not None for ep in self.endpoints):
                        # udpin, nobody heard yet: what we send would reach nobody.
                        self._wait(0.01)
                        continue
                    self._apply_due()
                    assert self.newest_echo_ms is not None  # an int in lockstep
                    bound_us = self.newest_echo_ms * 1000 + self.lead_us
                    if ap.t_us + step_us <= bound_us:
                        blocked_since = None
                        idle_reported = False
                    else:
                        if blocked_since is None:
                            blocked_since, idle_base_us = now, ap.t_us
                        idle_s = now - blocked_since - self.idle_s
                        if idle_s > 0:
                            bound_us = max(bound_us, idle_base_us + int(idle_s * 1e6))
                    if ap.t_us + step_us <= bound_us:
                        if blocked_since is not None:
                            if not idle_reported:
                                # Each stretch run without the client is named in the truth:
                                # the flight is not a function of the seed alone there.
                                ap.out.event("lockstep_idle", newest_echo_ms=self.newest_echo_ms)
                                idle_reported = True
                            self.counters["lockstep_idle"] += 1
                        self._step()
                        self._flush()
                    else:
                        self._wait(0.01)
                    continue
                speed = self.speed
                target_us = sim0_us + (now - wall0) * speed * 1e6
                if ap.t_us + step_us <= target_us:
                    self._step()
                    self._flush()
                    if (target_us - ap.t_us) / 1e6 > _MAX_LAG_SIM_S:
                        self.counters["overruns"] += 1
                        wall0, sim0_us = now, ap.t_us
                else:
                    self._wait((ap.t_us + step_us - target_us) / (speed * 1e6))
        except LinkError as e:
            # A link that cannot send ends the run: the caller reports it and can still
            # write the final truth record.
            self.wall_elapsed_s = self.clock() - start
            e.final = self.final()
            raise
        finally:
            self.wall_elapsed_s = self.clock() - start
        return self.final()

    def final(self) -> dict:
        link: dict[str, Any] = {
            "rx_frames": 0,
            "rx_bad_frames": 0,
            "rx_rejected_signature": 0,
            "tx_errors": 0,
        }
        sources: dict[str, dict[str, int]] = {}
        for ep in self.endpoints:
            link["rx_frames"] += ep.codec.counters["frames"]
            link["rx_bad_frames"] += ep.codec.counters["bad_frames"]
            link["rx_rejected_signature"] += ep.codec.counters["rejected_signature"]
            link["tx_errors"] += ep.tx_errors
            for src, st in ep.codec.source_stats().items():
                acc = sources.setdefault(src, {"frames": 0, "lost": 0})
                acc["frames"] += st["frames"]
                acc["lost"] += st["lost"]
        # Valid frames per sender and the frames its sequence numbers show were lost.
        link["rx_sources"] = sources
        link.update(self.counters)
        for c in self.companions:
            link["anemometer"] = {"sent": c.sent, "tx_errors": c.tx_errors}
        link["wall_s"] = round(self.wall_elapsed_s, 3)
        return self.ap.final_record({"link": link})
