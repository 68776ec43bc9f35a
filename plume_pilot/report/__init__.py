"""Tables, figures and REPRODUCTION.md from an experiment's outputs.

* :mod:`~plume_pilot.report.tables`: reading ``flights.csv``, the statistics, Table 1.
* :mod:`~plume_pilot.report.figures`: the paper's figures (object-oriented matplotlib, no
  backend needed), each PNG with a CSV of exactly the data it plots.
* :mod:`~plume_pilot.report.claims`: the paper's conclusions, one function per claim.
* :mod:`~plume_pilot.report.reproduction`: REPRODUCTION.md and the entry points.
* :mod:`~plume_pilot.report.strategies`: strategies side by side on the same worlds.
* :mod:`~plume_pilot.report.plume_mean`: the plume's time-mean concentration, the flight
  figures' backdrop.
* :mod:`~plume_pilot.report.vehicle_step`: the SITL multicopter's velocity step responses
  (sim/sitl/README.md's figure and table).

The report reads what the runner wrote and never imports it.
"""

from plume_pilot.report.claims import CLAIMS, Claim, conclusions, untested
from plume_pilot.report.figures import (
    FIG_NAMES,
    fig_lateral_pdf,
    fig_meandering_gusts,
    fig_paths,
    fig_success,
    fig_success_grid,
    fig_velocity_field,
)
from plume_pilot.report.reproduction import (
    CombinedReport,
    report_weight,
    reproduction_md,
    write_combined,
    write_experiment_outputs,
)
from plume_pilot.report.tables import (
    COUNTER_KEY,
    GUST_KEY,
    MEANDER_KEY,
    METRICS,
    PAPER_TABLE1,
    TABLE_TI,
    TI_KEY,
    read_flights,
    success_series,
    summarise,
    table1_columns,
    write_table1,
)

__all__ = [
    "CLAIMS",
    "COUNTER_KEY",
    "FIG_NAMES",
    "GUST_KEY",
    "MEANDER_KEY",
    "METRICS",
    "PAPER_TABLE1",
    "TABLE_TI",
    "TI_KEY",
    "Claim",
    "conclusions",
    "fig_lateral_pdf",
    "fig_meandering_gusts",
    "fig_paths",
    "fig_success",
    "fig_success_grid",
    "fig_velocity_field",
    "read_flights",
    "CombinedReport",
    "report_weight",
    "reproduction_md",
    "success_series",
    "summarise",
    "table1_columns",
    "untested",
    "write_combined",
    "write_experiment_outputs",
    "write_table1",
]
