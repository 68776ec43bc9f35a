"""Campaigns: many full-loop SITL flights over a grid, judged by ground truth.

* :mod:`~plume_pilot.campaign.spec`: the campaign file, its grid and flights.
* :mod:`~plume_pilot.campaign.flights`: one flight three ways (full loop against a SITL
  subprocess, the ideal vehicle, the straight-upwind baseline) and its verdict.
* :mod:`~plume_pilot.campaign.store`: the results directory (one part per flight, resume,
  flights.csv).
* :mod:`~plume_pilot.campaign.run`: the flights in worker processes, a progress line per
  flight, interruption, :func:`run_campaign`.
* :mod:`~plume_pilot.campaign.dask`: the same flights as tasks on a Dask cluster's workers.
* :mod:`~plume_pilot.campaign.report`: summary.json, summary.md and the figures.

The store, the worker pool, interruption and the Dask backend are the run plumbing the
experiment shares (:mod:`plume_pilot.running`).

The command line (``plume-pilot campaign``) lives in ``plume_pilot.cli.campaign``.
"""

from plume_pilot.campaign.spec import Campaign, CampaignSpec, Flight, load_campaign

__all__ = ["Campaign", "CampaignSpec", "Flight", "load_campaign"]
