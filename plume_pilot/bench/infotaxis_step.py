"""The pilot's step with infotaxis (``plume-pilot bench --infotaxis-step``): the time of the
navigator's step (N = 1) and of the whole search step (sensor, navigator, entropy rule,
arrival) over full flights of ``missions/infotaxis.yaml`` in the demo world, on the
campaign's in-process ideal vehicle, so the steps see the demo's detections and decisions
without a SITL competing for the cores. Wall time per call, ``time.perf_counter``."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from plume_common import resources
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.campaign.flights import IdealVehicle
from plume_pilot.mission import MissionRunner, load_mission
from plume_pilot.threshold import mission_in_world

# The pilot's step budget: one navigator step per 1 / step_hz (10 Hz in the mission).
# A Raspberry-Pi-class companion computer is taken as this many times slower than the
# bench machine (an assumption, stated beside the figures, not a measurement).
PI_SLOWDOWN = 4.0


def _timed(fn: Callable, into: list[float]) -> Callable:
    def wrapper(*a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            into.append(time.perf_counter() - t0)

    return wrapper


def _ms(x: list[float]) -> dict[str, float]:
    a = np.asarray(x) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def bench_infotaxis_step(
    n_flights: int = 3, seed: int = 0, mission: str | Path | None = None, scenario: str | Path | None = None
) -> dict:
    """Fly ``n_flights`` (world seeds ``seed``..) and time every navigator and search step."""
    sc = load_scenario(resources.resolve(scenario or "missions/sitl/demo.yaml"))
    m = mission_in_world(load_mission(resources.resolve(mission or "missions/infotaxis.yaml")), sc.world)
    nav_s: list[float] = []
    step_s: list[float] = []
    outcomes = []
    for i in range(n_flights):
        vehicle = IdealVehicle(sc, seed + i)
        runner = MissionRunner(m, vehicle, on_event=lambda t_s, text: None)
        # The bench times the real methods by wrapping them on this one runner.
        runner.plume.navigator.step = _timed(runner.plume.navigator.step, nav_s)  # type: ignore[method-assign]
        runner.plume.step = _timed(runner.plume.step, step_s)  # type: ignore[method-assign]
        vehicle.connect()
        outcomes.append(runner.run().outcome.value)
    budget_ms = 1e3 / m.strategy.step_hz
    nav, step = _ms(nav_s), _ms(step_s)
    return {
        "flights (seeds)": f"{n_flights} ({seed}-{seed + n_flights - 1}): {', '.join(outcomes)}",
        "steps timed": len(step_s),
        "navigator step median (ms)": nav["median"],
        "navigator step p99 (ms)": nav["p99"],
        "navigator step max (ms)": nav["max"],
        "search step median (ms)": step["median"],
        "search step p99 (ms)": step["p99"],
        "search step max (ms)": step["max"],
        "step budget (ms)": budget_ms,
        f"Pi-class (assumed {PI_SLOWDOWN:g}x slower) search step p99 (ms)": PI_SLOWDOWN * step["p99"],
        f"Pi-class margin at p99 (budget / {PI_SLOWDOWN:g} x p99)": budget_ms / (PI_SLOWDOWN * step["p99"]),
        f"Pi-class margin at max (budget / {PI_SLOWDOWN:g} x max)": budget_ms / (PI_SLOWDOWN * step["max"]),
    }
