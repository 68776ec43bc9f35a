"""Monte-Carlo experiments of Liberzon et al. (2018): fliers in the simulated puff plume.

``plume-pilot experiment FILE [FILE ...] --out DIR [--workers N] [--seed S] [--resume]``

An experiment file (``missions/paper/*.yaml``) declares only what it sweeps; everything
else is the project's single parameter set (``sim.config.WorldConfig`` and
``NavigatorParams`` defaults). Each combination of swept values is a *group*; each group
runs ``n_fields`` independent wind/plume fields with ``fliers_per_field`` fliers each.

How a field is flown (all fliers of a batch of fields advance together, one numpy step):
wind at the fliers -> detection -> navigator step on all fliers -> positions advance with the
commanded ground velocity -> puffs advance. Fliers start at rest at random positions in the
start region; a flight ends when the flier crosses x = 0 (it is then frozen) or at the time
limit. Fliers that never detect a puff are not flights: they are counted (n_never_started)
and left out of every statistic, as in the paper.

Reproducibility: field ``f`` of group ``g`` draws everything (wind/plume, start positions,
flier seeds) from ``SeedSequence(seed, spawn_key=(g, f))``, and no draw depends on which
other fields share its batch or process, so results are bit-identical for any ``--workers``
and any batching. Batches (fixed slices of a group's fields) are written to ``DIR/parts``
as they finish; ``--resume`` runs only the missing batches and rebuilds the outputs.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import io
import json
import math
import multiprocessing
import os
import shutil
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from queue import Empty
from typing import Any

import numpy as np

from plume_pilot import dataconf
from plume_pilot.dataconf import ConfigError
from plume_pilot.metrics import flight_metrics
from plume_pilot.navigation import Navigator, NavigatorParams, flier_seeds
from sim.config import WorldConfig
from sim.plume import PuffField
from sim.wind import WindField

# Sections a dotted override key may start with.
_SECTIONS = ("wind", "plume", "dt_s", "navigator")
# Resampling interval of the paths kept for figures, s.
_PATH_SAMPLE_S = 0.25


# -- experiment file schema ----------------------------------------------------------------
@dataclass(frozen=True)
class StartRegion:
    """Where fliers start, at rest: x uniform in [x_min_m, x_max_m] downstream of the source,
    y uniform in [-y_half_width_m, +y_half_width_m]."""

    x_min_m: float = 6.0
    x_max_m: float = 20.0
    y_half_width_m: float = 1.0

    def __post_init__(self) -> None:
        if not 0 <= self.x_min_m <= self.x_max_m:
            raise ValueError(f"x_min_m: need 0 <= x_min_m <= x_max_m, got {self.x_min_m}, {self.x_max_m}")
        if not self.y_half_width_m >= 0:
            raise ValueError(f"y_half_width_m: must be >= 0, got {self.y_half_width_m}")


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment file. ``sweep``/``fixed``/``reference`` use dotted keys into the
    shared parameter set: ``wind.*``, ``plume.*``, ``dt_s``, ``navigator.*``."""

    name: str = ""
    description: str = ""
    # Dotted key -> list of values; groups are the cartesian product, first key slowest.
    sweep: dict[str, Any] = field(default_factory=dict)
    # Dotted key -> value applied to every swept group (e.g. the strategy under test).
    fixed: dict[str, Any] = field(default_factory=dict)
    # Optional extra group: dotted key -> value applied instead of ``fixed``, e.g. the t_c
    # strategy as the reference point of the internal-counter sweep.
    reference: dict[str, Any] | None = None
    n_fields: int = 10
    fliers_per_field: int = 100
    radii_m: list[float] = field(default_factory=lambda: [0.15, 0.20, 0.25])
    start: StartRegion = field(default_factory=StartRegion)
    # Simulated time per field, s; a flier still flying then has not crossed.
    time_limit_s: float = 300.0
    seed: int = 2018
    # Fields per work unit (batch). Only speed depends on it, never the results.
    fields_per_batch: int = 10
    # Paths kept per group for figures (Fig. 4).
    sample_paths: int = 7

    def __post_init__(self) -> None:
        for name in ("n_fields", "fliers_per_field", "fields_per_batch"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.sample_paths < 0:
            raise ValueError(f"sample_paths: must be >= 0, got {self.sample_paths}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f"time_limit_s: must be > 0, got {self.time_limit_s}")
        if not self.radii_m or any(not r > 0 for r in self.radii_m):
            raise ValueError(f"radii_m: need a non-empty list of radii > 0, got {self.radii_m}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class Group:
    """One parameter combination: ``params`` are its swept values (for figures and tables),
    ``applied`` every dotted override it runs with (swept + fixed, or the reference's)."""

    index: int
    params: dict[str, Any]
    world: WorldConfig
    navigator: NavigatorParams
    reference: bool = False
    applied: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        if not self.params:
            return "defaults"
        return ", ".join(f"{k}={_fmt(v)}" for k, v in self.params.items())


def _fmt(v: Any) -> str:
    return v.value if hasattr(v, "value") else str(v)


def _nest(overrides: dict[str, Any], source: str, section: str) -> tuple[dict, dict]:
    """Dotted overrides -> (WorldConfig mapping, NavigatorParams mapping)."""
    world: dict = {}
    nav: dict = {}
    for key, value in overrides.items():
        parts = str(key).split(".")
        if parts[0] not in _SECTIONS or (parts[0] == "dt_s") != (len(parts) == 1) or len(parts) > 2:
            raise ConfigError(
                "unknown parameter (use wind.<name>, plume.<name>, navigator.<name> or dt_s)",
                f"{section}.{key}",
                source,
            )
        if parts[0] == "navigator":
            nav[parts[1]] = value
        elif parts[0] == "dt_s":
            world["dt_s"] = value
        else:
            world.setdefault(parts[0], {})[parts[1]] = value
    return world, nav


def _build(overrides: dict[str, Any], source: str, section: str) -> tuple[WorldConfig, NavigatorParams]:
    world, nav = _nest(overrides, source, section)
    w = dataconf.from_dict(WorldConfig, world, source=source, prefix=section)
    n = dataconf.from_dict(NavigatorParams, nav, source=source, prefix=f"{section}.navigator")
    return w, n


def resolve_groups(spec: ExperimentSpec, source: str = "") -> list[Group]:
    """All groups of an experiment, validated; errors name the file and the key."""
    for section in ("fixed", "reference"):
        data = getattr(spec, section)
        if data is not None:
            _build(data, source, section)
    keys = list(spec.sweep)
    values = []
    for k in keys:
        v = spec.sweep[k]
        if not isinstance(v, list) or not v:
            raise ConfigError("must be a non-empty list of values", f"sweep.{k}", source)
        for x in v:
            _build({k: x}, source, "sweep")
        values.append(v)
    combos: list[dict] = [{}]
    for k, v in zip(keys, values, strict=True):
        combos = [{**c, k: x} for c in combos for x in v]
    groups = []
    for c in combos:
        w, n = _build({**spec.fixed, **c}, source, "sweep")
        groups.append(Group(len(groups), c, w, n, applied={**spec.fixed, **c}))
    if spec.reference is not None:
        w, n = _build(dict(spec.reference), source, "reference")
        groups.append(
            Group(len(groups), dict(spec.reference), w, n, reference=True, applied=dict(spec.reference))
        )
    return groups


def load_spec(path: str | Path) -> tuple[ExperimentSpec, list[Group]]:
    spec = dataconf.load(ExperimentSpec, path)
    if not spec.name:
        spec = dataclasses.replace(spec, name=Path(path).stem)
    return spec, resolve_groups(spec, str(path))


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, "value") and not isinstance(obj, (int, float, str)):
        return obj.value
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def resolved_config(spec: ExperimentSpec, groups: list[Group], seed: int) -> dict:
    """The full configuration of a run: the spec, the seed, and every group's parameters."""
    return {
        "experiment": _jsonable(spec),
        "seed": seed,
        "shared_defaults": {"world": _jsonable(WorldConfig()), "navigator": _jsonable(NavigatorParams())},
        "groups": [
            {
                "group": g.index,
                "params": _jsonable(g.params),
                "reference": g.reference,
                "world": _jsonable(g.world),
                "navigator": _jsonable(g.navigator),
            }
            for g in groups
        ],
    }


# -- seeds -----------------------------------------------------------------------------------
def field_seed_sequence(seed: int, group: int, field_index: int) -> np.random.SeedSequence:
    """Everything random in field ``field_index`` of group ``group`` comes from this."""
    return np.random.SeedSequence(seed, spawn_key=(group, field_index))


def field_seed(seed: int, group: int, field_index: int) -> int:
    """A 64-bit fingerprint of the field's seed sequence, written to flights.csv."""
    return int(field_seed_sequence(seed, group, field_index).generate_state(1, np.uint64)[0])


# -- the vectorised runner -------------------------------------------------------------------
@dataclass(frozen=True)
class Batch:
    """A fixed slice of one group's fields: the unit of work and of resumption."""

    index: int
    group: int
    fields: tuple[int, ...]


def make_batches(spec: ExperimentSpec, groups: list[Group]) -> list[Batch]:
    out = []
    for g in groups:
        for s in range(0, spec.n_fields, spec.fields_per_batch):
            out.append(
                Batch(len(out), g.index, tuple(range(s, min(spec.n_fields, s + spec.fields_per_batch))))
            )
    return out


@dataclass
class FieldWorld:
    """The wind, puffs, fliers and navigator of ``F`` fields flown together."""

    wind: WindField
    puffs: PuffField
    xy0: np.ndarray  # (F*N, 2) start positions, m
    navigator: Navigator
    field_of: np.ndarray  # (F*N,) index of each flier's field within the batch


def build_fields(
    world: WorldConfig,
    nav: NavigatorParams,
    seed: int,
    group: int,
    fields: tuple[int, ...],
    n_fliers: int,
    start: StartRegion,
    duration_s: float,
) -> FieldWorld:
    wind_rngs, xy0, seeds = [], [], []
    for f in fields:
        wind_ss, start_ss, nav_ss = field_seed_sequence(seed, group, f).spawn(3)
        wind_rngs.append(np.random.default_rng(wind_ss))
        r = np.random.default_rng(start_ss)
        x = r.uniform(start.x_min_m, start.x_max_m, n_fliers)
        y = r.uniform(-start.y_half_width_m, start.y_half_width_m, n_fliers)
        xy0.append(np.stack([x, y], axis=1))
        seeds.append(flier_seeds(np.random.default_rng(nav_ss), n_fliers))
    wind = WindField(world.wind, wind_rngs, duration_s)
    return FieldWorld(
        wind=wind,
        puffs=PuffField(world.plume, wind),
        xy0=np.concatenate(xy0),
        navigator=Navigator(nav, np.concatenate(seeds)),
        field_of=np.repeat(np.arange(len(fields)), n_fliers),
    )


def advance(
    fw: FieldWorld, t_s: float, xy: np.ndarray, done: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of every flier of a batch: wind at the fliers, detection (fliers still
    flying), navigator, positions at the commanded ground velocity, then the puffs.

    ``xy`` (K, 2) m, ``done`` (K,) frozen fliers; returns (detected (K,), new xy (K, 2)).
    """
    nf = fw.wind.n_fields
    k_all = xy.shape[0]
    # Wind at every flier (also frozen ones) so each field's random stream is consumed
    # identically whatever the other fliers do.
    wind = fw.wind.velocity(t_s, xy.reshape(nf, k_all // nf, 2)).reshape(k_all, 2)
    if done.any():
        det = np.zeros(k_all, dtype=bool)
        active = ~done
        det[active] = fw.puffs.detect_points(fw.field_of[active], xy[active])
    else:
        det = fw.puffs.detect_points(fw.field_of, xy)
    vel = fw.navigator.step(t_s, det, wind).velocity_m_s
    vel[done] = 0.0
    new_xy = xy + vel * dt_s
    fw.puffs.step(dt_s)
    return det, new_xy


_COUNTERS = ("search_cycles", "counter_turns", "search_time_s", "detections")


def run_batch(
    spec: ExperimentSpec,
    group: Group,
    batch: Batch,
    seed: int,
    on_progress: Callable[[int], None] | None = None,
) -> dict:
    """Fly every flier of ``batch``; returns its rows and the sample paths for figures.

    ``on_progress(n)`` is told of flights as they end (crossings every 200 steps, the rest
    at the end of the batch); the counts add up to the batch's fliers.

    The whole trajectory is kept (float64, (steps+1, F*N, 2)) so metrics come from the
    shared ``metrics.flight_metrics``: 10 fields x 100 fliers x 6000 steps is ~100 MB.
    """
    t_begin = time.perf_counter()
    n = spec.fliers_per_field
    fw = build_fields(
        group.world, group.navigator, seed, group.index, batch.fields, n, spec.start, spec.time_limit_s
    )
    nf = len(batch.fields)
    k_all = nf * n
    dt = group.world.dt_s
    n_steps = int(math.floor(spec.time_limit_s / dt + 1e-9))
    traj = np.empty((n_steps + 1, k_all, 2))
    onset_log = np.zeros((n_steps + 1, k_all), dtype=bool)
    xy = fw.xy0.copy()
    traj[0] = xy
    started = np.zeros(k_all, dtype=bool)
    done = np.zeros(k_all, dtype=bool)
    start_step = np.full(k_all, -1, dtype=np.int64)
    end_step = np.full(k_all, n_steps, dtype=np.int64)
    final_counters = {c: np.zeros(k_all) for c in _COUNTERS}
    prev_det = np.zeros(k_all, dtype=bool)
    nav = fw.navigator
    last = n_steps
    reported = 0
    for k in range(n_steps):
        active = ~done
        det, new_xy = advance(fw, k * dt, xy, done, dt)
        newly = det & ~started
        start_step[newly] = k
        started |= det
        onset_log[k] = det & ~prev_det
        prev_det = det
        crossed = active & started & (xy[:, 0] > 0) & (new_xy[:, 0] <= 0)
        if crossed.any():
            # Counters as of the crossing: the navigator keeps stepping frozen fliers.
            for c in _COUNTERS:
                final_counters[c][crossed] = getattr(nav.state, c)[crossed]
            end_step[crossed] = k + 1
            done |= crossed
        xy = new_xy
        traj[k + 1] = xy
        if done.all():
            last = k + 1
            break
        if on_progress is not None and k % 200 == 199:
            n_done = int(done.sum())
            if n_done > reported:
                on_progress(n_done - reported)
                reported = n_done
    if on_progress is not None:
        on_progress(k_all - reported)
    for c in _COUNTERS:
        still = ~done
        final_counters[c][still] = getattr(nav.state, c)[still]
    end_step = np.minimum(end_step, last)
    t_axis = np.arange(last + 1) * dt

    rows = []
    for i in range(k_all):
        f = batch.fields[i // n]
        s0, s1 = int(start_step[i]), int(end_step[i])
        if s0 >= 0:
            m = flight_metrics(t_axis[s0 : s1 + 1], traj[s0 : s1 + 1, i], t_axis[s0])
        else:
            m = flight_metrics(t_axis[:1], traj[:1, i], None)
        row = {
            "group": group.index,
            "field": f,
            "flier": i % n,
            "field_seed": field_seed(seed, group.index, f),
            "x0_m": float(fw.xy0[i, 0]),
            "y0_m": float(fw.xy0[i, 1]),
            "started": bool(m.started),
            "t_start_s": float(t_axis[s0]) if s0 >= 0 else float("nan"),
            "crossed": bool(m.crossed),
            "crossing_y_m": m.crossing_y_m,
            "trajectory_length_m": m.trajectory_length_m,
            "flight_time_s": m.flight_time_s,
            "lateral_deviation": m.lateral_deviation,
            "search_time_s": float(final_counters["search_time_s"][i]),
            "search_cycles": int(final_counters["search_cycles"][i]),
            "counter_turns": int(final_counters["counter_turns"][i]),
            "detections": int(final_counters["detections"][i]),
        }
        for r in spec.radii_m:
            row[success_column(r)] = bool(m.success(r))
        rows.append(row)

    # Sample paths (Fig. 4): the first started fliers of the batch's first field.
    paths = []
    if batch.fields[0] == 0 and spec.sample_paths:
        stride = max(1, int(round(_PATH_SAMPLE_S / dt)))
        for i in np.nonzero(started[:n])[0][: spec.sample_paths]:
            s0, s1 = int(start_step[i]), int(end_step[i])
            ks = np.unique(np.append(np.arange(s0, s1 + 1, stride), s1))
            on = np.nonzero(onset_log[s0 : s1 + 1, i])[0] + s0
            paths.append(
                {
                    "flier": int(i),
                    "t_s": t_axis[ks].tolist(),
                    "x_m": traj[ks, i, 0].tolist(),
                    "y_m": traj[ks, i, 1].tolist(),
                    "detect_x_m": traj[on, i, 0].tolist(),
                    "detect_y_m": traj[on, i, 1].tolist(),
                    "success": rows[i][success_column(max(spec.radii_m))],
                }
            )
    return {"batch": batch.index, "rows": rows, "paths": paths, "compute_s": time.perf_counter() - t_begin}


def success_column(radius_m: float) -> str:
    return f"success_r{radius_m:g}m"


def velocity_snapshot(
    world: WorldConfig, seed: int, group: int, t_s: float = 40.0, duration_s: float = 300.0
) -> dict:
    """Fig. 2 data: the wind on a grid and the puff centres of one field at ``t_s``."""
    fw = build_fields(world, NavigatorParams(), seed, group, (0,), 1, StartRegion(), duration_s)
    dt = world.dt_s
    for _ in range(int(round(t_s / dt))):
        fw.puffs.step(dt)
    gx, gy = np.meshgrid(np.arange(0.0, 41.0, 2.0), np.arange(-3.0, 3.01, 0.5))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    vel = fw.wind.velocity(fw.puffs.t_s, grid[None])[0]
    snap = fw.puffs.snapshot()
    return {
        "t_s": snap["t_s"],
        "grid_x_m": grid[:, 0],
        "grid_y_m": grid[:, 1],
        "u_m_s": vel[:, 0],
        "v_m_s": vel[:, 1],
        "puff_x_m": snap["xy"][0, :, 0],
        "puff_y_m": snap["xy"][0, :, 1],
        "puff_sigma_h_m": snap["sigma_h_m"],
    }


# -- orchestration, incremental output, resume ----------------------------------------------
def _row_csv(rows: list[dict], columns: list[str], header: bool) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(columns)
    for r in rows:
        w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in columns])
    return buf.getvalue()


def flight_columns(spec: ExperimentSpec, groups: list[Group]) -> list[str]:
    swept = list(dict.fromkeys([k for g in groups for k in g.applied]))
    return [
        "experiment",
        "group",
        *swept,
        "field",
        "field_seed",
        "flier",
        "x0_m",
        "y0_m",
        "started",
        "t_start_s",
        "crossed",
        "crossing_y_m",
        "trajectory_length_m",
        "flight_time_s",
        "lateral_deviation",
        "search_time_s",
        "search_cycles",
        "counter_turns",
        "detections",
    ] + [success_column(r) for r in spec.radii_m]


def _decorate(rows: list[dict], spec: ExperimentSpec, group: Group, columns: list[str]) -> list[dict]:
    swept = columns[2 : columns.index("field")]
    for r in rows:
        r["experiment"] = spec.name
        for k in swept:
            r[k] = _fmt(group.applied[k]) if k in group.applied else ""
    return rows


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class Progress:
    """flights done / total, rate and ETA: a redrawn bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, stream: Any = None, min_interval_s: float = 2.0) -> None:
        self.total, self.done = total, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.base = 0
        self.min_interval_s = min_interval_s
        self._last = -1e9

    def start(self, already: int) -> None:
        self.done = self.base = already
        self.t0 = time.monotonic()
        self.update(0, force=True)

    def update(self, n: int, force: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if not (force or self.tty or now - self._last >= self.min_interval_s or self.done >= self.total):
            return
        self._last = now
        el = now - self.t0
        rate = (self.done - self.base) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        eta_s = f"{eta:5.0f}s" if math.isfinite(eta) else "    ?"
        msg = f"{self.done}/{self.total} flights  {rate:7.1f} flights/s  ETA {eta_s}"
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {msg}")
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()


def _config_hash(cfg: dict) -> str:
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()


_PROGRESS_QUEUE: Any = None


def _init_worker(queue: Any) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _worker(args: tuple) -> dict:
    spec, group, batch, seed = args
    return run_batch(spec, group, batch, seed, on_progress=_PROGRESS_QUEUE.put)


def _drain(queue: Any, prog: Progress) -> None:
    while True:
        try:
            n = queue.get_nowait()
        except Empty:
            return
        prog.update(n)


def run_experiment(
    spec: ExperimentSpec,
    groups: list[Group],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    stop_after_batches: int | None = None,
    make_report: bool = True,
) -> Path:
    """Run (or complete, with ``resume``) an experiment into ``out_dir``; returns it.

    ``stop_after_batches`` ends the run after that many new batches (as an interruption
    would), leaving a resumable directory; used by the tests.
    """
    t0 = time.monotonic()
    seed = spec.seed if seed is None else seed
    out = Path(out_dir)
    parts = out / "parts"
    cfg = resolved_config(spec, groups, seed)
    chash = _config_hash(cfg)
    manifest = out / "manifest.json"
    if resume and manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("config_hash") != chash:
            raise ConfigError(
                "--resume: DIR holds a run of a different experiment file or seed; "
                "use a new --out or run without --resume",
                source=str(out),
            )
    else:
        if parts.exists():
            shutil.rmtree(parts)
    parts.mkdir(parents=True, exist_ok=True)
    _atomic_write(
        manifest, json.dumps({"config_hash": chash, "experiment": spec.name, "seed": seed}, indent=1)
    )
    (out / "config.json").write_text(json.dumps(cfg, indent=1))
    batches = make_batches(spec, groups)
    done = {b.index for b in batches if (parts / f"b{b.index:04d}.done").exists()}
    todo = [b for b in batches if b.index not in done]
    columns = flight_columns(spec, groups)
    flights = out / "flights.csv"
    # Rebuild flights.csv from finished batches only: a row half-written at an interruption
    # is discarded.
    _assemble(out, batches, columns, only=done)
    n_of = {b.index: len(b.fields) * spec.fliers_per_field for b in batches}
    prog = progress or Progress(sum(n_of.values()))
    prog.start(sum(n_of[i] for i in done))
    if workers is None:
        workers = os.cpu_count() or 1
    workers = max(1, min(workers, len(todo) or 1))
    if stop_after_batches is not None:
        todo = todo[:stop_after_batches]

    with flights.open("a") as fh:

        def finish(res: dict) -> None:
            b = batches[res["batch"]]
            rows = _decorate(res["rows"], spec, groups[b.group], columns)
            text = _row_csv(rows, columns, header=False)
            _atomic_write(parts / f"b{b.index:04d}.csv", text)
            _atomic_write(parts / f"b{b.index:04d}.paths.json", json.dumps(res["paths"]))
            # The marker, written last: the batch is complete. It records the batch's compute time.
            (parts / f"b{b.index:04d}.done").write_text(json.dumps({"compute_s": res["compute_s"]}))
            fh.write(text)
            fh.flush()

        if workers == 1:
            for b in todo:
                finish(run_batch(spec, groups[b.group], b, seed, on_progress=prog.update))
        else:
            queue = multiprocessing.get_context().Queue()
            pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(queue,))
            with pool:
                pending = {pool.submit(_worker, (spec, groups[b.group], b, seed)) for b in todo}
                while pending:
                    finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    _drain(queue, prog)
                    for fut in finished:
                        finish(fut.result())
            # The workers have exited, so their last counts are in the queue.
            _drain(queue, prog)
    complete = all((parts / f"b{b.index:04d}.done").exists() for b in batches)
    if complete:
        _assemble(out, batches, columns)
        if make_report:
            from plume_pilot import report

            snap_group = _snapshot_group(groups)
            snap = velocity_snapshot(groups[snap_group].world, seed, snap_group)
            snap["group"] = snap_group
            compute_s = sum(_batch_compute_s(parts / f"b{b.index:04d}.done") for b in batches)
            report.write_experiment_outputs(
                out, spec, groups, cfg, snap, wall_time_s=time.monotonic() - t0, compute_s=compute_s
            )
    return out


def _batch_compute_s(marker: Path) -> float:
    try:
        return float(json.loads(marker.read_text())["compute_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return float("nan")


def _snapshot_group(groups: list[Group]) -> int:
    """Group for Fig. 2: the one closest to the shared defaults (TI 0.15 in the TI sweep)."""
    default = WorldConfig()
    for g in groups:
        if g.world == default:
            return g.index
    return groups[len(groups) // 2].index


def _assemble(out: Path, batches: list[Batch], columns: list[str], only: set[int] | None = None) -> None:
    """flights.csv = header + the rows of the finished batches, in batch order."""
    chunks = [_row_csv([], columns, header=True)]
    for b in batches:
        if only is not None and b.index not in only:
            continue
        p = out / "parts" / f"b{b.index:04d}.csv"
        if p.exists() and (out / "parts" / f"b{b.index:04d}.done").exists():
            chunks.append(p.read_text())
    _atomic_write(out / "flights.csv", "".join(chunks))


# -- CLI ---------------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run a paper experiment (Monte-Carlo fliers in the puff plume)",
        description="Run one or more experiment files (missions/paper/*.yaml). With one FILE the "
        "outputs go to DIR; with several, to DIR/<name>/ each, plus DIR/REPRODUCTION.md "
        "and the combined Fig. 7.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="experiment YAML file(s)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--workers", type=int, default=None, metavar="N", help="worker processes (default: all cores)"
    )
    p.add_argument("--seed", type=int, default=None, metavar="S", help="root seed (default: the file's seed)")
    p.add_argument("--resume", action="store_true", help="complete an interrupted run in DIR")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.seed is not None and args.seed < 0:
        print(f"error: --seed must be >= 0, got {args.seed}", file=sys.stderr)
        return 2
    try:
        loaded = [load_spec(f) for f in args.files]
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names = [s.name for s, _ in loaded]
    if len(set(names)) != len(names):
        print(f"error: experiment names must differ, got {names}", file=sys.stderr)
        return 2
    out = Path(args.out)
    dirs = []
    try:
        for spec, groups in loaded:
            d = out if len(loaded) == 1 else out / spec.name
            print(
                f"experiment {spec.name}: {len(groups)} groups x {spec.n_fields} fields x "
                f"{spec.fliers_per_field} fliers -> {d}",
                file=sys.stderr,
            )
            run_experiment(spec, groups, d, workers=args.workers, seed=args.seed, resume=args.resume)
            dirs.append(d)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    from plume_pilot import report

    if len(dirs) > 1:
        report.write_combined(out, dirs)
    print(f"done: {out}", file=sys.stderr)
    return 0
