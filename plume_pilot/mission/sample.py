"""What the runner logs: the mission phase and one :class:`Sample` (trajectory-log row)
per step; ``SAMPLE_FIELDS`` are the CSV columns, in order."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class MissionPhase(enum.Enum):
    PREFLIGHT = "PREFLIGHT"
    TAKEOFF = "TAKEOFF"
    TRANSIT = "TRANSIT"
    SEARCH = "SEARCH"
    SWEEP = "SWEEP"  # searching, sweeping for the plume before the first detection
    WIDE_CAST = "WIDE_CAST"
    WIND_HOLD = "WIND_HOLD"
    LINK_LOST = "LINK_LOST"
    ENDING = "ENDING"
    DONE = "DONE"


@dataclass
class Sample:
    """One row of the trajectory log."""

    t_s: float
    phase: str
    nav_phase: str
    pos_t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    odour: float
    odour_peak: float  # strongest reading since the previous step (what detection uses)
    odour_age_s: float
    detected: bool
    wind_n_m_s: float
    wind_e_m_s: float
    cmd_n_m_s: float
    cmd_e_m_s: float
    cmd_d_m_s: float
    mode: str
    battery_pct: float
    t_c_s: float


SAMPLE_FIELDS = list(Sample.__dataclass_fields__)


def sample_values(s: Sample) -> list:
    """A sample's values in ``SAMPLE_FIELDS`` order: what ``dataclasses.asdict(s).values()``
    gives for these scalar fields, without its recursive deep copy (a tenth of the pilot's
    CPU per logged step)."""
    return [getattr(s, f) for f in SAMPLE_FIELDS]
