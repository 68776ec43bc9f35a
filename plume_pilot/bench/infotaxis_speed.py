"""Infotaxis's speed in the experiments, beside the cast-and-surge strategies', measured in
one run (``plume-pilot bench --infotaxis-speed``).

* The navigator alone: N fliers all searching (a first detection at t = 0, then onsets at
  a seeded 0.6 Hz per flier, a steady wind), the compiled twin (``_infotaxis_kernel``) and
  its numpy reference on the same detections, beside the cast-and-surge ``Navigator``
  (``crossing_time``, numpy). Flier-steps per second of wall time (median of repeats; the
  numpy reference once, on fewer steps) and of CPU time (``process_time``: this process's
  own, which a loaded machine slows less), and their ratios.
* The runner's batch (``experiment.batch.run_batch``): F fields x N fliers at TI 0.15 from
  the paper's starts for the time limit, with its straight-upwind twins, flown by infotaxis
  and by ``crossing_time`` (the fused compiled loop) on the same fields and starts: wall
  and CPU time, and infotaxis flier-steps flown (from each started flier's first detection
  to its end) per second.
* Memory: the navigator's state per flier (its arrays' bytes), and for 10^4 fliers that
  state plus what the runner keeps per flier of the batch (trajectory and onset log over
  the time limit); the batch's peak resident set of this process.
"""

from __future__ import annotations

import resource
import statistics
import time
from typing import Any

import numpy as np

from plume_pilot.experiment import batch
from plume_pilot.experiment.spec import ExperimentSpec, make_batches, resolve_groups
from plume_pilot.infotaxis import InfotaxisNavigator, make_navigator
from plume_pilot.navigation import NavigatorParams, Strategy

_ONSET_P = 0.03  # per 0.05 s step: 0.6 Hz
_DT_S = 0.05


def _fly_navigator(nav: Any, hits: np.ndarray, wind: np.ndarray) -> tuple[float, float]:
    """Wall and CPU seconds of stepping ``nav`` through ``hits`` (steps, N)."""
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(hits.shape[0]):
        nav.step(k * _DT_S, hits[k], wind)
    return time.perf_counter() - w0, time.process_time() - c0


def _navigator_rates(n: int, steps: int, repeats: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**63, size=n, dtype=np.uint64)
    hits = rng.random((steps, n)) < _ONSET_P
    hits[0] = True
    wind = np.tile([1.0, 0.0], (n, 1))
    info = NavigatorParams(strategy=Strategy.INFOTAXIS)
    cast = NavigatorParams()
    _fly_navigator(make_navigator(info, seeds[:4], compiled=True), hits[:60, :4], wind[:4])  # compile
    runs: dict[str, list[tuple[float, float]]] = {"compiled": [], "cast": []}
    for _ in range(repeats):  # in turn, so load drifts hit both
        runs["compiled"].append(_fly_navigator(make_navigator(info, seeds, compiled=True), hits, wind))
        runs["cast"].append(_fly_navigator(make_navigator(cast, seeds), hits, wind))
    ref_steps = max(20, steps // 4)
    ref = _fly_navigator(make_navigator(info, seeds), hits[:ref_steps], wind)
    rate = {k: n * steps / statistics.median(w for w, _ in v) for k, v in runs.items()}
    cpu = {k: n * steps / statistics.median(c for _, c in v) for k, v in runs.items()}
    rate["numpy"], cpu["numpy"] = n * ref_steps / ref[0], n * ref_steps / max(ref[1], 1e-9)
    return {
        "navigator alone": f"{n} fliers all searching, onsets 0.6 Hz, {steps} steps x {repeats} "
        f"(numpy {ref_steps} x 1)",
        "infotaxis compiled flier-steps/s (wall, median)": rate["compiled"],
        "infotaxis numpy reference flier-steps/s (wall)": rate["numpy"],
        "cast-and-surge Navigator flier-steps/s (wall, median)": rate["cast"],
        "infotaxis compiled flier-steps/s (CPU)": cpu["compiled"],
        "infotaxis numpy reference flier-steps/s (CPU)": cpu["numpy"],
        "compiled / numpy (wall)": rate["compiled"] / rate["numpy"],
        "compiled / numpy (CPU)": cpu["compiled"] / cpu["numpy"],
        "cast-and-surge Navigator flier-steps/s (CPU)": cpu["cast"],
        "cast-and-surge / infotaxis compiled (wall)": rate["cast"] / rate["compiled"],
        "cast-and-surge / infotaxis compiled (CPU)": cpu["cast"] / cpu["compiled"],
    }


def _batch(strategy: str, n_fields: int, n_fliers: int, time_limit_s: float) -> dict[str, Any]:
    spec = ExperimentSpec(
        name="bench",
        sweep={"wind.turbulence_intensity": [0.15]},
        fixed={"navigator.strategy": strategy},
        n_fields=n_fields,
        fliers_per_field=n_fliers,
        fields_per_batch=n_fields,
        time_limit_s=time_limit_s,
        sample_paths=0,
    )
    group = resolve_groups(spec, "bench")[0]
    b = make_batches(spec, [group])[0]
    w0, c0 = time.perf_counter(), time.process_time()
    rows = batch.run_batch(spec, group, b, spec.seed)["rows"]
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    mine = [r for r in rows if not r["baseline"] and r["started"]]
    steps = sum(round(r["flight_time_s"] / _DT_S) for r in mine)
    return {"wall": wall, "cpu": cpu, "steps": steps, "started": len(mine)}


def _state_bytes_per_flier(n: int = 64) -> float:
    nav = InfotaxisNavigator(NavigatorParams(strategy=Strategy.INFOTAXIS), np.arange(n, dtype=np.uint64))
    arrays = [v for v in vars(nav).values() if isinstance(v, np.ndarray)]
    arrays += [v for v in vars(nav.state).values() if isinstance(v, np.ndarray)]
    shared = nav.cell_u.nbytes + nav.cell_w.nbytes + nav._model_row.nbytes
    return (sum(a.nbytes for a in arrays) - shared) / n


def bench_infotaxis_speed(
    n_fields: int = 10,
    n_fliers: int = 100,
    time_limit_s: float = 300.0,
    nav_steps: int = 400,
    repeats: int = 3,
    seed: int = 1,
) -> dict[str, Any]:
    """The three measurements of this module's docstring, as one bench section."""
    n = n_fields * n_fliers
    res = _navigator_rates(n, nav_steps, repeats, seed)
    _batch("infotaxis", 1, 4, 5.0)  # compile and load everything once
    _batch("crossing_time", 1, 4, 5.0)
    info = _batch("infotaxis", n_fields, n_fliers, time_limit_s)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    cast = _batch("crossing_time", n_fields, n_fliers, time_limit_s)
    res["runner batch"] = (
        f"{n_fields} fields x {n_fliers} fliers, TI 0.15, paper's starts, {time_limit_s:g} s, "
        "with the upwind twins"
    )
    res["infotaxis batch wall (s)"] = info["wall"]
    res["infotaxis batch CPU (s)"] = info["cpu"]
    res["crossing_time batch wall (s), fused loop"] = cast["wall"]
    res["crossing_time batch CPU (s), fused loop"] = cast["cpu"]
    res["infotaxis / crossing_time batch CPU"] = info["cpu"] / cast["cpu"]
    res["infotaxis flier-steps flown (started fliers)"] = f"{info['steps']:,} ({info['started']} started)"
    res["infotaxis batch flier-steps/s (wall)"] = info["steps"] / info["wall"]
    res["infotaxis batch flier-steps/s (CPU)"] = info["steps"] / info["cpu"]
    res["crossing_time batch flier-steps/s (CPU), fused loop"] = cast["steps"] / cast["cpu"]
    per = _state_bytes_per_flier()
    kept = (round(time_limit_s / _DT_S) + 1) * (2 * 8 + 1)  # trajectory float64 x 2, onset bool
    res["navigator state per flier (kB)"] = per / 1e3
    res["runner's kept arrays per flier over the limit (kB)"] = kept / 1e3
    res["10^4 fliers in one batch: state + kept arrays (MB)"] = 1e4 * (per + kept) / 1e6
    res["infotaxis batch peak RSS of this process (MB)"] = rss_mb
    return res
