"""``plume-pilot bench``: the experiment runner, the SITL and the pilot's setpoint stream,
measured in one run (the command line is ``plume_pilot.cli.bench``).

:data:`SECTIONS` are the SITL and pilot sections after the runner's: the SITL at its
20x target and flat out; the pilot's stream at 1x and over 20 consecutive flights
at 20x (no offboard-loss failsafe may fire).

Modules: ``runner`` (the experiment runner's speed and memory), ``curves`` (its cost against
fliers and live puffs), ``dask`` (Dask scaling), ``sitl`` (the SITL's real-time factor),
``flight`` (the pilot's setpoint stream and command latency), ``soak`` (junk, many lockstep
flights, unsigned commands), ``field_flight`` (full-loop field flights' wall time and CPU),
``infotaxis_step`` and ``infotaxis_speed`` (infotaxis in the pilot's step and in the
experiments).
"""

from __future__ import annotations

from collections.abc import Callable

from plume_pilot.bench.experiment import bench_runner, bench_sweep, peak_memory_mb
from plume_pilot.bench.flight import bench_fly
from plume_pilot.bench.sitl import bench_sitl

SECTIONS: tuple[tuple[str, Callable[[], dict]], ...] = (
    ("bench_sitl: 20x, one client at 20 Hz", lambda: bench_sitl(speed=20.0, duration_s=120.0)),
    ("bench_sitl: flat out (1000x asked)", lambda: bench_sitl(speed=1000.0, duration_s=300.0)),
    ("bench_fly: 1x, 1 flight", lambda: bench_fly(speed=1.0, n_flights=1)),
    ("bench_fly: 20x, 20 consecutive flights", lambda: bench_fly(speed=20.0, n_flights=20)),
)

__all__ = ["SECTIONS", "bench_fly", "bench_runner", "bench_sitl", "bench_sweep", "peak_memory_mb"]
