"""What a campaign's MOX flights' navigator read: the share of the search (from the first
detection on) it was in odour on the detector's detections, on ``OdourDetector.present``
(recomputed from the raw readings, as ``plume_pilot.mission.replay.feed`` does) and in truth
(the SITL's concentration at the vehicle, 4 Hz, at or above the threshold); onsets of each;
for a false arrival, the last detection the arrival rule heard and where it was.

    python docs/mox_navigator_diagnosis.py CAMPAIGN_OUT MISSION.yaml

Positions are the truth's plume frame (x downwind of the source, y crosswind, m).
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from plume_pilot.campaign.spec import told_sensor
from plume_pilot.detector import OdourDetector
from plume_pilot.mission.replay import read_track
from plume_pilot.mission.schema import load_mission
from plume_pilot.threshold import sensor_in_world
from sim.sitl.launch import load_scenario


def flight(d: Path, mission_path: Path) -> dict:
    """The shares, onsets and last heard detection of one flight directory."""
    mission = load_mission(mission_path)
    scen = load_scenario(d / "scenario.yaml")
    sensor = told_sensor(sensor_in_world(mission.sensor, scen.world), scen)
    thr = sensor.filled_threshold
    det = OdourDetector(sensor)
    states = [s for s in map(json.loads, open(d / "truth.jsonl")) if s["type"] == "state"]
    tt = np.array([s["t_s"] for s in states])
    tc = np.array([s["odour"] for s in states])
    txy = np.array([s["plume_xy_m"] for s in states])
    n = raw_in = now_in = true_in = raw_on = now_on = 0
    prev_raw = prev_now = started = False
    heard = None
    for r in read_track(d / "trajectory.csv"):
        det.update(np.array([r.raw]), t_s=r.t_s)
        now = r.detected and bool(det.in_odour()[0])
        started = started or r.detected
        if not started:
            continue
        k = min(int(np.searchsorted(tt, r.t_s)), len(tt) - 1)
        n += 1
        raw_in += r.detected
        now_in += now
        true_in += bool(tc[k] >= thr)
        raw_on += r.detected and not prev_raw
        now_on += now and not prev_now
        prev_raw, prev_now = r.detected, now
        if now:
            heard = (r.t_s, float(det.present[0]) / thr, r.raw / thr, txy[k].tolist())
    n = max(n, 1)
    return {
        "raw": raw_in / n,
        "present": now_in / n,
        "truth": true_in / n,
        "onsets": (raw_on, now_on),
        "heard": heard,
        "end_xy": txy[-1].tolist(),
    }


def main(argv: list[str]) -> int:
    out, mission_path = Path(argv[0]), Path(argv[1])
    rows = {int(r["flight"]): r for r in csv.DictReader(open(out / "flights.csv"))}
    shares: dict[str, list[float]] = {"raw": [], "present": [], "truth": []}
    for i, r in sorted(rows.items()):
        if r.get("odour_sensor") != "mox":
            continue
        f = flight(out / "flights" / f"f{i:04d}", mission_path)
        for k in shares:
            shares[k].append(f[k])
        print(
            f"f{i} seed {r['seed']} TI {r['turbulence_intensity']} meander {r['meander_amplitude_m_s']} "
            f"{r['autopilot']} {r['arrival']} closest {float(r['closest_approach_m']):.1f} m | in odour: "
            f"detections {f['raw']:.2f} present {f['present']:.2f} truth {f['truth']:.2f} | onsets "
            f"{f['onsets'][0]} / {f['onsets'][1]} | end x {f['end_xy'][0]:.1f} y {f['end_xy'][1]:.1f}"
        )
        if r["arrival"] == "false" and f["heard"] is not None:
            t, now, raw, xy = f["heard"]
            print(
                f"   last detection heard: t {t:.1f} s, present {now:.1f} thr, raw {raw:.1f} thr, "
                f"x {xy[0]:.1f} y {xy[1]:.1f} m"
            )
    if shares["raw"]:
        med = {k: statistics.median(v) for k, v in shares.items()}
        print(f"median share in odour over {len(shares['raw'])} MOX flights: {med}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
