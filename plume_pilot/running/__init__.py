"""Run plumbing shared by the experiment and the campaign: a run's results directory and how it
is written, resumed and interrupted, whatever the run computes.

* :mod:`~plume_pilot.running.rundir`: one run per ``--out`` (a run's own files, the manifest
  naming its kind; refused unless resumed or replaced).
* :mod:`~plume_pilot.running.files`: atomic writes, the configuration hash a resume checks, the
  JSON of configurations and records.

Nothing here imports ``sim`` (the fly command records its summary with these helpers) nor
the experiment or the campaign: they import it.
"""
