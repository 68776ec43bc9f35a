"""A mission scripted in Python with the same public parts ``plume-pilot fly`` uses.

Instead of hovering until odour arrives, this mission first sweeps crosswind (growing
zigzag) until the first detection, then hands over to the moth navigator; everything else
(take-off, failsafes, geofence clamping, arrival, end action) is the stock runner's.

    python missions/example_script.py --connect udpin:0.0.0.0:14540 [--mission missions/demo.yaml]

Try it against the bundled SITL (two terminals):

    plume-pilot sitl --scenario missions/sitl/demo.yaml --mavlink udpout:127.0.0.1:14540
    python missions/example_script.py --connect udpin:127.0.0.1:14540 --mission missions/demo.yaml
"""

from __future__ import annotations

import argparse
import sys

from plume_pilot.mission import (
    Mission,
    MissionEnd,
    MissionRunner,
    WideCast,
    WideCastConfig,
    load_mission,
)
from plume_pilot.vehicle import VehicleError
from plume_pilot.vehicle.mavlink import MavlinkVehicle


def sweep_until_odour(runner: MissionRunner, sweep: WideCastConfig) -> None:
    """Crosswind zigzag until the odour threshold is crossed (or the sweep times out)."""
    m = runner.m
    tel = runner.v.telemetry()
    cast = WideCast(sweep, tel.t_s)
    runner.event("sweeping crosswind for the plume")
    while True:
        tel = runner.fly_step(tel)  # link, takeover, battery, geofence, max time
        if tel.odour is not None and tel.odour >= m.strategy.odour_threshold:
            runner.event(f"odour {tel.odour:.3g}: handing over to the navigator")
            return
        if cast.expired(tel.t_s):
            raise MissionEnd("plume_lost", "crosswind sweep found no odour", sweep.then)
        wind = tel.wind_ned_m_s if tel.wind_valid(m.failsafes.wind_stale_s) else (0.0, 0.0)
        runner.command(*cast.velocity(tel.t_s, wind), m.search_altitude_m)
        runner.record(tel, False)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="udpin:0.0.0.0:14540")
    ap.add_argument("--mission", help="mission YAML (default: built-in defaults)")
    args = ap.parse_args()
    mission = load_mission(args.mission) if args.mission else Mission()
    vehicle = MavlinkVehicle(args.connect)
    try:
        vehicle.connect(timeout_s=15)
    except VehicleError as e:
        print(e, file=sys.stderr)
        return 3
    runner = MissionRunner(mission, vehicle)
    try:
        try:
            runner.preflight()
            runner.take_off()
            runner.transit()
            sweep_until_odour(runner, WideCastConfig(leg_s=6.0, growth=1.3, speed_m_s=0.8, max_s=90.0))
            runner.search()
        except MissionEnd as end:
            runner.event(f"END {end.outcome}: {end.reason}")
            runner.finish(end.action)
            print(f"outcome: {end.outcome}")
            return {"arrived": 0, "link_lost": 3}.get(end.outcome, 1)
        except VehicleError as e:
            print(f"vehicle failure: {e}", file=sys.stderr)
            return 3
    finally:
        vehicle.close()
    return 1


if __name__ == "__main__":
    sys.exit(main())
