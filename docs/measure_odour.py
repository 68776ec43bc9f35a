"""The measurements behind the odour sensor and ground-source sections of the READMEs.

``python docs/measure_odour.py delay``: first-detection delay after a puff onset on the MOX
preset's response (noise C*/30, read at 20 Hz), uncompensated, rising-edge compensated
(``sensor.preset: mox``) and the one-step symmetric inversion (``sensor.lag_s: 1``), medians
of 20 seeds, and their false detections in 1500 s of clean air.

``python docs/measure_odour.py profile Z VERTICAL_RATIO``: the share of time C >= C* and the
mean and largest C/C* on the centreline at height Z, for a source at 2 m and a reflecting
ground source, in the demo world (3 seeds x 240 s at 4 Hz after 60 s). VERTICAL_RATIO
``surface_layer`` is ``plume.vertical_spread: surface_layer`` (``sim.vertical``) instead.
"""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from plume_common.sensor_presets import ODOUR_PRESETS
from plume_pilot.bundled_sitl import load_scenario
from plume_pilot.detector import DetectorParams, OdourDetector
from sim.plume import PuffField, reference_threshold
from sim.sitl.sensor import OdourResponse
from sim.wind import WindField


def mox_readings(c_of_t, t_end_s: float, noise: float, seed: int) -> list[tuple[float, float]]:
    pre = ODOUR_PRESETS["mox"]
    c = {"v": 0.0}
    r = OdourResponse(
        lambda: c["v"], rise_s=pre.rise_s, decay_s=pre.decay_s, noise=noise, rng=np.random.default_rng(seed)
    )
    out = []
    for k in range(round(t_end_s / 0.01) + 1):  # exposure refreshed at 100 Hz, read at 20 Hz
        t = k * 0.01
        c["v"] = c_of_t(t)
        r.update(t)
        if k % 5 == 0:
            out.append((t, r.read(t)))
    return out


def delay() -> None:
    cases = {
        "plain": DetectorParams(),
        "mox": DetectorParams(preset="mox"),
        "lag_s 1": DetectorParams(lag_s=1.0),
    }
    for amp in (1.5, 2.0, 5.0, 20.0):
        d: dict[str, list[float]] = {k: [] for k in cases}
        for seed in range(20):
            r = mox_readings(lambda t, a=amp: a if 1.0 <= t < 3.0 else 0.0, 4.0, 1 / 30, seed)
            for k, p in cases.items():
                det = OdourDetector(p.with_threshold(1.0))
                hit = next((t for t, y in r if det.update(np.array([y]), t_s=t)[0]), math.nan)
                d[k].append(hit - 1.0)
        print(f"puff {amp:4.1f} C*: " + "  ".join(f"{k} {np.nanmedian(v):+.2f} s" for k, v in d.items()))
    for k, p in cases.items():
        hits = n = 0
        for seed in range(5):
            det = OdourDetector(p.with_threshold(1.0))
            for t, y in mox_readings(lambda t: 0.0, 300.0, 1 / 30, 100 + seed):
                hits += bool(det.update(np.array([y]), t_s=t)[0])
                n += 1
        print(f"clean air, {k}: {hits} false detections in {n} readings ({n / 20:.0f} s)")


def profile(z_m: float, vertical_ratio: str) -> None:
    sc = load_scenario("missions/sitl/demo.yaml")
    xs = np.array([0.5, 1, 2, 3, 5, 7.5, 10, 15, 20, 30, 40])
    if vertical_ratio == "surface_layer":
        base = dataclasses.replace(sc.world.plume, vertical_spread="surface_layer")
    else:
        base = dataclasses.replace(sc.world.plume, vertical_ratio=float(vertical_ratio))
    cases = {
        # With a vertical spread of metres the 2 m source's puffs reach the ground too.
        "source at 2 m": dataclasses.replace(
            base, source_height_m=2.0, ground_reflection=base.vertical_spread == "surface_layer"
        ),
        "ground, reflecting": dataclasses.replace(base, source_height_m=0.0, ground_reflection=True),
    }
    thr = reference_threshold(sc.world.plume)
    print(f"z = {z_m} m, vertical_ratio {vertical_ratio}; x (m): " + " ".join(f"{x:>7g}" for x in xs))
    for name, plume in cases.items():
        mean, frac, peak, n = np.zeros(xs.size), np.zeros(xs.size), np.zeros(xs.size), 0
        for seed in (1, 2, 3):
            f = PuffField(plume, WindField.single(sc.world.wind, np.random.default_rng(seed), 400.0))
            xy = np.zeros((1, xs.size, 2))
            xy[0, :, 0] = xs
            for k in range(round(300 / 0.05)):
                f.step(0.05)
                if f.t_s >= 60 and k % 5 == 0:
                    c = f.concentration(xy, z_m)[0] / thr
                    mean, frac, peak, n = mean + c, frac + (c >= 1), np.maximum(peak, c), n + 1
        print(f"{name:20s} P(C>=C*): " + " ".join(f"{v:7.3f}" for v in frac / n))
        print(f"{'':20s} mean C/C*: " + " ".join(f"{v:7.2g}" for v in mean / n))
        print(f"{'':20s} max C/C*:  " + " ".join(f"{v:7.2g}" for v in peak))


if __name__ == "__main__":
    if sys.argv[1:2] == ["delay"]:
        delay()
    else:
        profile(float(sys.argv[2]), sys.argv[3])
