"""A run's progress on the console: done of total, the rate and the time left."""

from __future__ import annotations

import math
import sys
import time
from typing import Any


class Progress:
    """flights done / total, rate and ETA: a redrawn bar on a terminal, plain lines otherwise.

    The rate is counted from the first flights reported, not from the start: the start-up
    (worker processes, the kernel's compilation, tens of seconds on a cold cache) is no part
    of it, and until a second report there is no rate and no ETA to show."""

    def __init__(
        self, total: int, stream: Any = None, min_interval_s: float = 2.0, clock: Any = time.monotonic
    ) -> None:
        self.total, self.done = total, 0
        self.clock = clock
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s
        self._last = -1e9
        self._first: tuple[float, int] | None = None  # (time, flights done) at the first report

    def start(self, already: int) -> None:
        self.done = already
        self._first = None
        self.update(0, force=True)

    def rate(self, now: float) -> float:
        """Done per second at ``now`` since the first report (NaN until one to count from)."""
        if self._first is not None and now > self._first[0] and self.done > self._first[1]:
            return (self.done - self._first[1]) / (now - self._first[0])
        return math.nan

    def eta_s(self, now: float) -> float:
        """Seconds left at :meth:`rate` (NaN while it is unknown)."""
        rate = self.rate(now)
        return (self.total - self.done) / rate if math.isfinite(rate) else math.nan

    def write(self, line: str) -> None:
        """A line of its own, flushed."""
        self.stream.write(line + "\n")
        self.stream.flush()

    def update(self, n: int, force: bool = False) -> None:
        self.done += n
        now = self.clock()
        if n > 0 and self._first is None:
            self._first = (now, self.done)
        if not (force or self.tty or now - self._last >= self.min_interval_s or self.done >= self.total):
            return
        self._last = now
        rate = self.rate(now)
        frac = self.done / self.total if self.total else 1.0
        msg = f"{self.done}/{self.total} flights"
        if math.isfinite(rate):
            msg += f"  {rate:7.1f} flights/s"
            if self.done < self.total:
                msg += f"  ETA {(self.total - self.done) / rate:5.0f}s"
        if self.done >= self.total:
            msg += "  done"
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r\x1b[K[{bar:<30}] {msg}")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        else:
            self.write(msg)
