"""Monte-Carlo experiments of Liberzon et al. (2018): fliers in the simulated puff plume.

* :mod:`~plume_pilot.experiment.spec`: the experiment file, its groups, batches and seeds.
* :mod:`~plume_pilot.experiment.env`: the vectorised environment (wind, puffs, odour
  sensors of F fields x N fliers; ``reset(seeds)`` / ``step(velocities)``).
* :mod:`~plume_pilot.experiment.batch`: one batch flown (the detector and navigator as the
  policy), by the strategy and by its straight-upwind twins; the numpy reference.
  :mod:`~plume_pilot.experiment.rows`: a pass's rows and sample paths from its flights.
* :mod:`~plume_pilot.experiment.fused`: the same batch in one compiled loop (numba), bit for
  bit; its numba kernels are the subpackage :mod:`~plume_pilot.experiment.kernels`, its kept flights
  :mod:`~plume_pilot.experiment.trajectories`, its warm-up :mod:`~plume_pilot.experiment.warm`.
* :mod:`~plume_pilot.experiment.run`: running an experiment's batches with progress,
  :func:`run_experiment`; :mod:`~plume_pilot.running.workers` (worker processes and
  interruption, :class:`RunInterrupted`) or
  :mod:`~plume_pilot.running.dask_backend` (a Dask cluster) fly them.
* :mod:`~plume_pilot.experiment.store`: the results directory (parts, resume, flights.csv),
  a :class:`~plume_pilot.running.store.RunStore` of the run plumbing the campaign shares
  (:mod:`plume_pilot.running`).
* :mod:`~plume_pilot.experiment.start`: the start region's width from each group's world;
  :mod:`~plume_pilot.experiment.plume_stats`: the plume statistics beside the results.

The command line (``plume-pilot experiment``) lives in ``plume_pilot.cli``; it calls
:func:`load_spec` and :func:`run_experiment`.
"""

from plume_pilot.experiment.env import FlierEnv, Observation, make_plume, sense
from plume_pilot.experiment.run import (
    FieldWorld,
    advance,
    build_fields,
    run_batch,
    run_experiment,
    run_experiments,
    velocity_snapshot,
)
from plume_pilot.experiment.spec import (
    Batch,
    ExperimentSpec,
    Group,
    StartRegion,
    field_seed,
    field_seed_sequence,
    field_streams,
    load_spec,
    make_batches,
    resolve_groups,
    resolved_config,
    success_column,
)
from plume_pilot.experiment.store import Store, flight_columns

__all__ = [
    "Batch",
    "ExperimentSpec",
    "FieldWorld",
    "FlierEnv",
    "Group",
    "Observation",
    "StartRegion",
    "Store",
    "advance",
    "build_fields",
    "field_seed",
    "field_seed_sequence",
    "field_streams",
    "flight_columns",
    "load_spec",
    "make_batches",
    "make_plume",
    "resolve_groups",
    "resolved_config",
    "run_batch",
    "run_experiment",
    "run_experiments",
    "sense",
    "success_column",
    "velocity_snapshot",
]
