"""The bundled SITL as the pilot's faces set it up (the demo, the campaign, the benches, the
test harness): the scenario loaded from a file, the world's detection threshold and the
runner, from the SITL's own library ``sim.sitl.launch``."""

from __future__ import annotations

from sim.sitl.launch import build_runner, load_scenario, world_threshold

__all__ = ["build_runner", "load_scenario", "world_threshold"]
