"""The pilot's bench: setpoint rate, command latency and setpoint-loss failsafes over
consecutive SITL flights (``plume-pilot bench``'s fly section)."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np

from plume_common import resources
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.flight import fly_mission
from plume_pilot.mission import Mission, load_mission
from plume_pilot.threshold import mission_in_world
from plume_pilot.vehicle import VehicleError
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.process import SitlProcess


def bench_fly(
    speed: float,
    n_flights: int,
    *,
    autopilot: str = "px4",
    scenario: str | Path | None = None,
    mission: str | Path | None = None,
    seed: int = 0,
) -> dict:
    """Fly ``n_flights`` consecutive SITL flights at ``speed`` x real time and report the
    setpoint rate and command latency sustained in vehicle time, and the setpoint-loss
    failsafes the SITL's truth file records (PX4 offboard loss / ArduPilot GUIDED timeout;
    there should be none).

    Rates are counted in the pilot's estimate of vehicle time at each send: mean, worst and
    1st-percentile setpoints per vehicle second (sliding 1-s windows), windows below 10 Hz,
    longest gap. Latency is COMMAND_LONG -> COMMAND_ACK, in vehicle and wall seconds.
    Each flight is ``missions/bench.yaml`` (take off, <= 25 s of search, land) in
    ``missions/sitl/demo.yaml`` with seed ``seed + i``."""
    scen = Path(scenario or resources.demo_scenario())
    mis = load_mission(mission or resources.bench_mission())
    mis = mission_in_world(mis, load_scenario(scen).world)
    with tempfile.TemporaryDirectory() as tmp:
        flights = [_flight(scen, mis, speed, autopilot, seed + i, Path(tmp), i) for i in range(n_flights)]
    return _figures(flights, speed, n_flights, autopilot)


def _flight(scen: Path, mis: Mission, speed: float, autopilot: str, seed: int, tmp: Path, i: int) -> dict:
    """Flight ``i`` (its truth and SITL log in ``tmp``): its setpoint stream, command
    latencies and setpoint-loss failsafes; or the link failure that ended it."""
    truth = tmp / f"truth{i}.jsonl"
    sitl_log = tmp / f"sitl{i}.log"
    vehicle = MavlinkVehicle("udpin:127.0.0.1:0")
    port = vehicle.open()
    try:
        with SitlProcess(
            scen, port, speed=speed, autopilot=autopilot, seed=seed, truth=truth, log=sitl_log
        ) as sitl:
            res = fly_mission(mis, vehicle, None, quiet=True)
    except VehicleError as e:
        tail = sitl_log.read_text()[-2000:] if sitl_log.exists() else ""
        return {
            "outcome": f"link failure: {e}",
            "sitl_returncode": sitl.returncode,
            "sitl_log_tail": tail,
            "offboard_loss_failsafes": 0,
            "command_latency_vehicle_s": [],
            "command_latency_wall_s": [],
            "mean_rate_hz": None,
        }
    events = [json.loads(line) for line in truth.read_text().splitlines() if line.strip()]
    # PX4 offboard loss, or ArduPilot's GUIDED velocity timeout: the setpoint stream
    # starved in the autopilot's own clock.
    lost = sum(
        1
        for e in events
        if e.get("type") == "event" and e.get("event") in ("offboard_loss_failsafe", "guided_timeout")
    )
    lat = res.stream["commands"]
    return {
        "outcome": res.outcome.outcome,
        "mean_rate_hz": res.stream.get("mean_rate_hz"),
        "min_rate_1s_hz": res.stream.get("min_rate_1s_hz"),
        "p01_rate_1s_hz": res.stream.get("p01_rate_1s_hz"),
        "windows_1s": res.stream.get("windows_1s", 0),
        "windows_below_10hz": res.stream.get("windows_below_10hz", 0),
        "max_gap_s": res.stream.get("max_gap_s"),
        "command_latency_vehicle_s": [c["vehicle_s"] for c in lat],
        "command_latency_wall_s": [c["wall_s"] for c in lat],
        "offboard_loss_failsafes": lost,
    }


def _figures(flights: list[dict], speed: float, n_flights: int, autopilot: str) -> dict:
    """The bench's record over the flights' records."""
    lat_v = [x for f in flights for x in f["command_latency_vehicle_s"]]
    lat_w = [x for f in flights for x in f["command_latency_wall_s"]]
    fin = [f for f in flights if f["mean_rate_hz"] is not None and math.isfinite(f["mean_rate_hz"])]
    return {
        "speed": speed,
        "n_flights": n_flights,
        "autopilot": autopilot,
        "setpoint_rate_hz_mean": float(np.mean([f["mean_rate_hz"] for f in fin])) if fin else float("nan"),
        "setpoint_rate_hz_worst_1s": float(min(f["min_rate_1s_hz"] for f in fin)) if fin else float("nan"),
        "setpoint_rate_hz_p01_1s": float(min(f["p01_rate_1s_hz"] for f in fin)) if fin else float("nan"),
        "setpoint_windows_1s": int(sum(f["windows_1s"] for f in fin)),
        "setpoint_windows_below_10hz": int(sum(f["windows_below_10hz"] for f in fin)),
        "setpoint_max_gap_s": float(max(f["max_gap_s"] for f in fin)) if fin else float("nan"),
        "command_latency_vehicle_s_median": float(np.median(lat_v)) if lat_v else float("nan"),
        "command_latency_vehicle_s_max": float(np.max(lat_v)) if lat_v else float("nan"),
        "command_latency_wall_s_median": float(np.median(lat_w)) if lat_w else float("nan"),
        "offboard_loss_failsafes": int(sum(f["offboard_loss_failsafes"] for f in flights)),
        "outcomes": [f["outcome"] for f in flights],
        "failures": [f for f in flights if f["outcome"].startswith("link failure")],
    }
