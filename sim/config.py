"""The world's parameters in one place: wind, plume, and the simulation step.

The defaults are the project's single parameter set for every experiment and for SITL;
the README explains each value the paper leaves open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from plume_common.errors import ParameterError
from sim.plume import PlumeParams
from sim.wind import WindParams


@dataclass(frozen=True)
class WorldConfig:
    wind: WindParams = field(default_factory=WindParams)
    plume: PlumeParams = field(default_factory=PlumeParams)
    # Simulation step, s. Detections are sampled at this rate (t_c resolution).
    dt_s: float = 0.05

    def __post_init__(self) -> None:
        if not (isinstance(self.dt_s, (int, float)) and math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ParameterError("dt_s", f"must be > 0, got {self.dt_s!r}")
        # Per step, dt is Eq. (2)'s increment itself and must stay within the fluctuations'
        # time scale; held, the fluctuation is held for advection_step_s, which a step
        # must not skip.
        if self.dt_s > self.plume.advection_step_s:
            raise ParameterError(
                "dt_s", f"must not exceed plume.advection_step_s ({self.plume.advection_step_s})"
            )
