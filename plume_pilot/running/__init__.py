"""Run plumbing shared by the experiment and the campaign: a run's results directory and how it
is written, resumed and interrupted, whatever the run computes.

* :mod:`~plume_pilot.running.rundir`: one run per ``--out`` (a run's own files, the manifest
  naming its kind; refused unless resumed or replaced).
* :mod:`~plume_pilot.running.store`: a run's directory as a store (manifest, config hash
  checked on resume, finished parts, ``flights.csv`` appended and flushed).
* :mod:`~plume_pilot.running.files`: atomic writes, the configuration hash a resume checks, the
  JSON of configurations and records.
* :mod:`~plume_pilot.running.workers`: the tasks in worker processes, and interruption
  (SIGINT, SIGTERM: :class:`~plume_pilot.running.workers.RunInterrupted`, finished results
  kept); :mod:`~plume_pilot.running.dask_backend`: the same tasks on a Dask cluster.
* :mod:`~plume_pilot.running.progress`: done of total, the rate and the time left on the
  console (the campaign's line per flight is one).

Nothing here imports ``sim`` (what the workers should compile before forking is the
caller's ``warm_up``; a flight's summary is written with :mod:`~plume_pilot.running.files`,
and the fly command loads no simulator), nor the experiment or the campaign: they import it.
"""
