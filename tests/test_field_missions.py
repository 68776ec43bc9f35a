"""The field mission's copies stay the field mission: a copy that only adds a strategy's
settings must not fall behind the rules it was copied from (the infotaxis copy once flew
without the far leash, the confirming pass's zigzag and the dwell)."""

from __future__ import annotations

import dataclasses

from plume_common import resources
from plume_pilot.mission import load_mission


def test_the_strategies_mission_is_the_field_mission_with_a_wider_belief_grid() -> None:
    field = load_mission(resources.mission_file("field.yaml"))
    copy = load_mission(resources.resolve("campaign/field_strategies_mission.yaml"))
    grid = copy.strategy.navigator.infotaxis
    assert grid != field.strategy.navigator.infotaxis  # the one difference, and it is there
    nav = dataclasses.replace(field.strategy.navigator, infotaxis=grid)
    assert copy == dataclasses.replace(field, strategy=dataclasses.replace(field.strategy, navigator=nav))
    # It holds the field starts: 40 m downwind, the sweep's two legs, and 10 m off the axis.
    assert grid.grid_upwind_m >= 44.0 and grid.grid_half_width_m > 10.0
