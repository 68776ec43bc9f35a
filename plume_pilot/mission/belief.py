"""Infotaxis in flight: what the pilot reads from the navigator's belief over the source
position (``plume_pilot.infotaxis``).

* The source estimate: the belief's most probable cell, in the frame the navigator is fed
  (local NED north, east), with an uncertainty, the RMS distance of the belief's mass from
  that cell (at least half a cell: the grid resolves no better).
* The entropy arrival rule (``arrival.max_entropy_bits``): the belief's Shannon entropy, in
  bits. 2^S is the number of equally likely cells the belief is worth, so S <= 2 bits says
  the source is pinned down to about four cells.
* The reach check: the belief's grid lies around the first detection, which can be where
  the search begins; a source farther upwind (or across) than the grid reaches is outside
  every cell and can never be found.
"""

from __future__ import annotations

import math

import numpy as np

from plume_pilot.infotaxis import InfotaxisNavigator
from plume_pilot.mission.upwind_edge import SourceEstimate
from plume_pilot.navigation import NavigatorParams, Strategy


def belief_estimate(nav: InfotaxisNavigator, n_reentries: int, edge_odour: float) -> SourceEstimate | None:
    """The belief's maximum as a :class:`SourceEstimate` (None before the first detection)."""
    b = nav.belief(0)
    if b is None:
        return None
    xy = nav.cell_positions_m(0)
    k = int(np.argmax(b))
    d2 = ((xy - xy[k]) ** 2).sum(axis=1)
    spread = math.sqrt(float((b * d2).sum()))
    half_cell = 0.5 * nav.params.infotaxis.cell_m
    return SourceEstimate(float(xy[k, 0]), float(xy[k, 1]), max(spread, half_cell), n_reentries, edge_odour)


def check_belief_reach(nav: NavigatorParams, downwind_m: float, crosswind_m: float) -> tuple[str, str] | None:
    """Why an infotaxis belief cannot hold a source ``downwind_m`` upwind and ``crosswind_m``
    across of where the search begins (the key and the reason), or None if it can (or the
    strategy is not infotaxis)."""
    if nav.strategy is not Strategy.INFOTAXIS:
        return None
    ip = nav.infotaxis
    if downwind_m > ip.grid_upwind_m:
        return (
            "strategy.navigator.infotaxis.grid_upwind_m",
            f"the grid reaches {ip.grid_upwind_m:g} m upwind of the first detection, less than the "
            f"start's {downwind_m:.1f} m downwind of the source",
        )
    if abs(crosswind_m) > ip.grid_half_width_m:
        return (
            "strategy.navigator.infotaxis.grid_half_width_m",
            f"the grid's half width {ip.grid_half_width_m:g} m is less than the start's "
            f"{abs(crosswind_m):.1f} m crosswind offset from the source",
        )
    return None
