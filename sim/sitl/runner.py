"""I/O runner: puts an ``Autopilot`` on UDP endpoints and drives its sim clock.

Clock modes (all timing rules stay in sim time; only *how fast* sim time passes changes):

* ``speed K``: sim time = K x wall time. If the machine cannot keep up, the sim runs as
  fast as it can and the lag is dropped every 0.5 s wall (``overruns`` counted) rather
  than bursting to catch up.
* ``lockstep``: until the client first echoes vehicle time, the sim runs at 1x. The client
  echoes with ``SET_POSITION_TARGET_LOCAL_NED.time_boot_ms`` (the newest vehicle time it
  has seen) or by answering the TIMESYNC requests the vehicle then sends at 10 Hz. From the
  first echo on, sim time never runs more than ``LOCKSTEP_LEAD_MS`` (250 ms) ahead of the
  newest echoed time, and advances as fast as the client's echoes allow. If no newer echo
  arrives for ``LOCKSTEP_IDLE_S`` (1 s wall) - a client that stopped streaming, or a
  link-drop fault - the sim advances at 1x until echoes resume (logged as
  ``lockstep_idle`` counts), so a silent client cannot freeze it.

Input is polled between every step, so a message is stamped with the sim time of the step
it arrives in, whatever the speed.
"""

from __future__ import annotations

import json
import math
import select
import time
from collections.abc import Callable
from typing import IO

from sim.sitl.autopilot import COMPID, SYSID, Autopilot
from sim.sitl.link import Packer, UdpEndpoint

LOCKSTEP_LEAD_MS = 250
LOCKSTEP_IDLE_S = 1.0
_MAX_LAG_WALL_S = 0.5


class TruthWriter:
    """JSON lines, flushed per record (a killed run still leaves a readable file)."""

    def __init__(self, fh: IO[str]) -> None:
        self.fh = fh

    def __call__(self, rec: dict) -> None:
        self.fh.write(json.dumps(rec, allow_nan=False, default=_json_default) + "\n")
        self.fh.flush()


def _json_default(o: object) -> object:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class Runner:
    def __init__(self, autopilot: Autopilot, urls: list[str], speed: float = 1.0, lockstep: bool = False,
                 duration_s: float | None = None, signing_key: bytes | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a finite number > 0, got {speed}")
        self.ap = autopilot
        self.speed = float(speed)
        self.lockstep = lockstep
        self.duration_s = duration_s
        self.clock = clock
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

    def _poll(self) -> None:
        ap = self.ap
        for ep in self.endpoints:
            for m in ep.receive():
                if m.get_srcSystem() == SYSID and m.get_srcComponent() == COMPID:
                    continue  # our own traffic reflected back
                ap.handle(m)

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
        """Run until --duration or a stop request; returns the final truth record."""
        ap = self.ap
        step_us = ap.step_us
        start = wall0 = self.clock()
        sim0_us = ap.t_us
        blocked_since: float | None = None
        idle_base_us = 0
        try:
            while not self._done():
                now = self.clock()
                self._poll()
                if self.lockstep and ap.last_echo_ms is not None:
                    bound_us = ap.last_echo_ms * 1000 + LOCKSTEP_LEAD_MS * 1000
                    if ap.t_us + step_us <= bound_us:
                        blocked_since = None
                    else:
                        if blocked_since is None:
                            blocked_since, idle_base_us = now, ap.t_us
                        idle_s = now - blocked_since - LOCKSTEP_IDLE_S
                        if idle_s > 0:
                            bound_us = max(bound_us, idle_base_us + int(idle_s * 1e6))
                    if ap.t_us + step_us <= bound_us:
                        if blocked_since is not None:
                            self.counters["lockstep_idle"] += 1
                        ap.step()
                        self._flush()
                    else:
                        self._wait(0.01)
                    continue
                # Speed mode (and lockstep before the first echo, at 1x).
                speed = 1.0 if self.lockstep else self.speed
                target_us = sim0_us + (now - wall0) * speed * 1e6
                if ap.t_us + step_us <= target_us:
                    ap.step()
                    self._flush()
                    lag_s = (target_us - ap.t_us) / (speed * 1e6)
                    if lag_s > _MAX_LAG_WALL_S:
                        self.counters["overruns"] += 1
                        wall0, sim0_us = now, ap.t_us
                else:
                    self._wait((ap.t_us + step_us - target_us) / (speed * 1e6))
        finally:
            self.wall_elapsed_s = self.clock() - start
        return self.final()

    def final(self) -> dict:
        link = {"rx_frames": 0, "rx_bad_frames": 0, "rx_rejected_signature": 0, "tx_errors": 0}
        for ep in self.endpoints:
            link["rx_frames"] += ep.codec.counters["frames"]
            link["rx_bad_frames"] += ep.codec.counters["bad_frames"]
            link["rx_rejected_signature"] += ep.codec.counters["rejected_signature"]
            link["tx_errors"] += ep.tx_errors
        link.update(self.counters)
        link["wall_s"] = round(self.wall_elapsed_s, 3)
        return self.ap.final_record({"link": link})
