"""Loading the compiled batch loop ahead of the work (``experiment.fused``)."""

from __future__ import annotations

from plume_pilot.detector import DetectorParams
from plume_pilot.experiment import batch, fused
from plume_pilot.experiment.spec import ExperimentSpec, StartRegion, make_batches, resolve_groups
from sim.config import WorldConfig


def warm_up() -> None:
    """Load the compiled loop (and the metrics' and streaming kernels) now, by flying one
    flier for a few steps both ways: a process that forks workers calls this first, so each
    worker does not load them again (~1 s each)."""
    if not fused.supported(WorldConfig(), DetectorParams()):
        return
    s = ExperimentSpec(
        name="warm_up", n_fields=1, fliers_per_field=1, time_limit_s=0.2, start=StartRegion(6, 6, 0.0)
    )
    g = resolve_groups(s)[0]
    b = make_batches(s, [g])[0]
    was = batch.TRAJECTORY_BUDGET_BYTES
    try:
        for budget in (was, 0):
            batch.TRAJECTORY_BUDGET_BYTES = budget
            batch.run_batch(s, g, b, 0)
    finally:
        batch.TRAJECTORY_BUDGET_BYTES = was
