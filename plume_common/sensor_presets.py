"""Odour sensor presets: the response time constants and noise of real sensors, by name.

One table for the SITL's sensor model (``sim.sitl.sensor``, scenario ``sensors.odour_preset``)
and the mission's detector (``plume_pilot.detector``, ``sensor.preset``), so a mission told
"mox" compensates exactly the sensor the SITL flies. ``sim/sitl/README.md`` ("Odour sensor")
gives the sources and how the figures were converted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# t90 (time to 90 % of a step) of a first-order response: t90 = tau ln 10.
T90_PER_TAU = math.log(10.0)


@dataclass(frozen=True)
class OdourPreset:
    """One sensor's response: rise and decay time constants tau (s, 63 % of a step) and the
    noise standard deviation as a fraction of the detection threshold (see the README)."""

    rise_s: float
    decay_s: float
    noise_per_threshold: float
    reference: str


# The detection threshold is set at 10 times the sensor's detection limit, and a detection
# limit is 3 standard deviations of the zero reading (IUPAC's 3-sigma convention): noise =
# threshold / 30. The threshold is the user's choice; odour_noise overrides it.
_NOISE_PER_THRESHOLD = 1.0 / 30.0

ODOUR_PRESETS: dict[str, OdourPreset] = {
    # Today's default: the concentration itself.
    "ideal": OdourPreset(0.0, 0.0, 0.0, "no lag, no noise"),
    # A pumped photo-ionisation detector (e.g. Aurora Scientific 100A/200B fast-response PID,
    # 800 sccm sample flow): tau 0.1 s (t90 0.23 s) both ways. A diffusion-mode PID (ION
    # Science MiniPID: t90 < 3 s) is much slower: give odour_rise_s/odour_decay_s for one.
    "pid": OdourPreset(0.1, 0.1, _NOISE_PER_THRESHOLD, "pumped PID, tau 0.1 s"),
    # A heated metal-oxide sensor in open air (Figaro TGS 26xx class): responds in about a
    # second, recovers several times slower (Schmuker et al. 2016; Martinez et al. 2019;
    # Monroy et al. 2012: recovery up to tens of seconds).
    "mox": OdourPreset(1.0, 5.0, _NOISE_PER_THRESHOLD, "MOX, tau rise 1 s, decay 5 s"),
}


def odour_preset(name: str) -> OdourPreset:
    """The preset called ``name``; ValueError naming the allowed ones otherwise."""
    if not isinstance(name, str) or name not in ODOUR_PRESETS:
        raise ValueError(f"must be one of {list(ODOUR_PRESETS)}, got {name!r}")
    return ODOUR_PRESETS[name]
