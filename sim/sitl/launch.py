"""The bundled SITL set up from a scenario file: the library under its command line
(``python -m sim.sitl``, ``plume-pilot sitl``) and the pilot's faces that fly in it.

Loads the scenario YAML strictly (``plume_common.dataconf``) into ``sim.sitl.Scenario`` and
builds the ``SitlAutopilot`` core on ``sim.sitl.io_loop.Runner`` (MAVLink 2 over UDP).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from plume_common import resources
from plume_common.dataconf import load
from sim.plume import reference_threshold
from sim.sitl.anemometer import AnemometerPort
from sim.sitl.autopilot import SitlAutopilot
from sim.sitl.io_loop import Runner
from sim.sitl.scenario import Scenario


def load_scenario(path: str | Path | None) -> Scenario:
    """The scenario at ``path`` (or the bundled default, or built-in defaults)."""
    if path is None:
        default = resources.default_scenario()
        if default.exists():
            return load(Scenario, default)
        return Scenario()
    return load(Scenario, path)


def world_threshold(scenario: Scenario) -> float:
    """The detection threshold of the scenario's world (the SITL's odour sensor reports
    concentrations of its plume): what a mission flown in it leaves to the world."""
    return reference_threshold(scenario.world.plume)


def build_runner(
    scenario: Scenario,
    autopilot: str,
    urls: Sequence[str],
    *,
    speed: float = 1.0,
    lockstep: bool = False,
    lead_ms: int = 100,
    idle_s: float = 1.0,
    duration_s: float | None = None,
    seed: int = 0,
    truth_sink: Callable[[dict], None] | None = None,
    signing_key: bytes | None = None,
    anemometer: tuple[str, int] | None = None,
) -> Runner:
    """The SITL ready to run (``runner.run()`` returns the final truth record; stop it with
    ``runner.request_stop``, close it with ``runner.close``). ``anemometer`` (host, port):
    serve the onboard anemometer there (sim.sitl.anemometer). Raises ValueError or OSError
    for an endpoint it cannot use."""
    ap = SitlAutopilot(scenario, autopilot, seed=seed, truth_sink=truth_sink, lockstep_timesync=lockstep)
    companions = [AnemometerPort(ap, *anemometer)] if anemometer is not None else []
    try:
        return Runner(
            ap,
            list(urls),
            speed=speed,
            lockstep=lockstep,
            duration_s=duration_s,
            signing_key=signing_key,
            lead_ms=lead_ms,
            idle_s=idle_s,
            companions=companions,
        )
    except BaseException:
        for c in companions:  # the Runner closes them itself once it holds them
            c.close()
        raise
