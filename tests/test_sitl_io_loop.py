"""The I/O loop's clock in speed mode, on an injected clock (no sockets, no wall time):
sim time follows SPEED x the clock, and after a stall the lag beyond 0.1 s of sim time is
dropped instead of being run off in a burst the client could not answer."""

from __future__ import annotations

import pytest
from sitl_util import scenario

from sim.sitl import SitlAutopilot
from sim.sitl.io_loop import Runner


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def _run(speed: float, duration_s: float, stall_at_s: float, stall_wall_s: float):
    ap = SitlAutopilot(scenario(), "px4", seed=0)
    clock = FakeClock()
    runner = Runner(ap, [], speed=speed, duration_s=duration_s, clock=clock)
    # Waiting for the next step advances the injected clock instead of sleeping.
    runner._wait = lambda timeout_s: setattr(clock, "t_s", clock.t_s + max(timeout_s, 1e-6))
    trace = []  # (clock s, sim s) after every step
    step = ap.step
    stalled = []

    def traced_step(dt_s=None):
        step(dt_s)
        trace.append((clock.t_s, ap.t_s))
        if not stalled and ap.t_s >= stall_at_s:
            stalled.append(True)
            clock.t_s += stall_wall_s  # the process was descheduled / paused by GC

    ap.step = traced_step
    final = runner.run()
    runner.close()
    return final, trace


@pytest.mark.parametrize("speed", [1.0, 20.0])
def test_speed_mode_follows_the_clock_and_drops_a_stall_instead_of_bursting(speed):
    stall_wall_s = 0.5
    final, trace = _run(speed, duration_s=8.0, stall_at_s=4.0, stall_wall_s=stall_wall_s)
    assert final["t_s"] == pytest.approx(8.0)
    # Sim time run at any one clock instant (a burst) never exceeds the 0.1 s lag bound + a step.
    burst = {}
    for wall, sim in trace:
        burst.setdefault(wall, [sim, sim])[1] = sim
    assert max(b - a for a, b in burst.values()) <= 0.1 + 0.01 + 1e-9
    # Before and after the stall sim time runs at SPEED x the clock.
    (w0, s0), (w1, s1) = trace[0], [p for p in trace if p[1] <= 4.0 + 1e-9][-1]
    assert (s1 - s0) / (w1 - w0) == pytest.approx(speed, rel=0.02)
    after = [p for p in trace if p[1] > 4.5]
    (w2, s2), (w3, s3) = after[0], after[-1]
    assert (s3 - s2) / (w3 - w2) == pytest.approx(speed, rel=0.02)
    # The stall's sim time was dropped, once: total wall = run time + the stall.
    assert final["link"]["overruns"] == 1
    assert trace[-1][0] - trace[0][0] == pytest.approx(8.0 / speed + stall_wall_s, abs=0.02)
