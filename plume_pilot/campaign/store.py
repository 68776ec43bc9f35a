"""The campaign's results directory: one part per finished flight, resume, ``flights.csv``.

``DIR/parts/fNNNN.json`` holds a finished flight's record (full loop, ideal, baseline),
written atomically (temporary file, then rename) after the flight's logs in
``DIR/flights/fNNNN/``, so an interruption at any instant leaves each flight either kept
whole or absent. Each new flight's row is appended to ``flights.csv`` (flushed) as it
finishes; opening the store and finishing the campaign rebuild it from the parts in flight
order. A flight that was cut short has its log directory cleared when it is flown again.

A fresh run first removes the previous run's files (:data:`RUN_FILES`; nothing else in the
directory), so a directory never mixes two campaigns (the manifest, resume and the appended
``flights.csv``: :class:`~plume_pilot.running.store.RunStore`); :func:`claim_out` is the
command line's check that an ``--out`` holding one is only resumed or replaced when asked.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Container
from pathlib import Path
from typing import Any

from plume_pilot.campaign.spec import Campaign
from plume_pilot.running.files import atomic_write, json_default, row_csv
from plume_pilot.running.rundir import RunFiles, claim
from plume_pilot.running.store import RunStore

# The measures of each of the three flights, as flights.csv columns (prefix per flight kind).
_MEASURES = (
    "outcome",
    "arrival",
    "closest_approach_m",
    "crossed",
    "crossing_abs_y_m",
    "final_distance_m",
    "estimate_error_m",
)
_FULL_EXTRA = (
    "failsafes",
    "setpoint_mean_hz",
    "setpoint_min_1s_hz",
    "setpoint_windows_below_10hz",
    "setpoint_max_gap_s",
    "wall_s",
    "sim_s",
    "lockstep_idle_steps",
    "error",
)
# "upwind_sitl": the straight-upwind baseline through the full loop (``sitl_baseline``).
KINDS = ("full", "ideal", "upwind", "upwind_sitl")


def kinds(campaign: Campaign) -> tuple[str, ...]:
    """The flights each world of ``campaign`` is flown by."""
    return KINDS if campaign.spec.sitl_baseline else KINDS[:3]


def baseline_kind(flown: Container[str]) -> str:
    """The straight-upwind baseline the full loop is compared with, of the kinds ``flown``:
    the one through the full loop where there is one (only the strategy differs)."""
    return "upwind_sitl" if "upwind_sitl" in flown else "upwind"


# What a campaign writes in its directory (the store's files, then the report's).
RUN_FILES = RunFiles(
    "campaign",
    frozenset(
        {
            "manifest.json",
            "config.json",
            "flights.csv",
            "parts",
            "flights",
            "summary.json",
            "summary.md",
            "outcome_map.png",
            "errors.png",
        }
    ),
)


def claim_out(out: Path, *, resume: bool, force: bool) -> None:
    """Refuse (:class:`ConfigError`) an ``--out`` that already holds a campaign unless
    ``resume`` or ``force`` (which removes the old campaign's files)."""
    what = ""
    try:
        n = json.loads((out / "manifest.json").read_text()).get("flights")
        done = len(list((out / "parts").glob("f*.json")))
        what = f"{done} of {n} flights done"
    except (OSError, ValueError, AttributeError):
        pass
    claim(out, RUN_FILES, resume=resume, force=force, what=what)


def success_key(r: float) -> str:
    return f"{float(r):g}"


def columns(campaign: Campaign) -> list[str]:
    grid = campaign.grid_keys
    cols = ["flight", "seed", *grid]
    if "autopilot" not in grid:
        cols.append("autopilot")
    cols.append("sitl_mode")
    radii = [success_key(r) for r in campaign.scenario.radii_m]
    for kind in kinds(campaign):
        pre = "" if kind == "full" else f"{kind}_"
        cols += [pre + m for m in _MEASURES]
        cols += [f"{pre}success_{r}" for r in radii]
        if kind == "full":
            cols += list(_FULL_EXTRA)
    return cols


def flat_row(record: dict, campaign: Campaign) -> dict:
    """One flights.csv row from a flight's record."""
    row: dict[str, Any] = {
        "flight": record["flight"],
        "seed": record["seed"],
        "sitl_mode": record["sitl_mode"],
    }
    row.update(record["cell"])
    row.setdefault("autopilot", record["autopilot"])
    for kind in kinds(campaign):
        rec = record.get(kind)
        pre = "" if kind == "full" else f"{kind}_"
        for r in campaign.scenario.radii_m:
            row[f"{pre}success_{success_key(r)}"] = (
                "" if rec is None else rec["success"].get(success_key(r), "")
            )
        for m in _MEASURES:
            row[pre + m] = "" if rec is None else rec[m]
        if kind == "full":
            assert rec is not None  # every record has its full-loop flight (the report reads it too)
            for m in _FULL_EXTRA:
                v = rec[m]
                row[m] = ";".join(v) if isinstance(v, list) else v
    return row


class CampaignStore(RunStore):
    """One campaign's results directory."""

    def __init__(self, out_dir: str | Path, campaign: Campaign, sitl_mode: str) -> None:
        super().__init__(out_dir, RUN_FILES)
        self.logs = self.out / "flights"
        self.campaign = campaign
        self.sitl_mode = sitl_mode
        self.columns = columns(campaign)

    def part(self, i: int) -> Path:
        return self.parts / f"f{i:04d}.json"

    def flight_dir(self, i: int) -> Path:
        return self.logs / f"f{i:04d}"

    def open(self, resume: bool) -> None:
        """A fresh run removes the previous run's files (:data:`RUN_FILES`); ``resume`` keeps
        them, but only for the same campaign (file contents, flights, seed, SITL mode).
        Rebuilds flights.csv."""
        meta = {
            "config_hash": self.campaign.config_hash(self.sitl_mode),
            "campaign": self.campaign.spec.name,
            "flights": self.campaign.n_flights,
            "seed": self.campaign.seed,
            "sitl_mode": self.sitl_mode,
        }
        cfg = {**self.campaign.config(), "sitl_mode": self.sitl_mode}
        self.begin(
            meta,
            json.dumps(cfg, indent=1, default=str),
            resume,
            mismatch="--resume: DIR holds a campaign of a different file, --flights, --seed or SITL "
            "mode; use a new --out, or --force to replace it",
            absent="--resume: no campaign to resume here (no manifest.json)",
        )
        self.logs.mkdir(parents=True, exist_ok=True)
        self.assemble()
        self.append_rows()

    def finished(self) -> set[int]:
        return {i for i in range(self.campaign.n_flights) if self.part(i).exists()}

    def complete(self) -> bool:
        return len(self.finished()) == self.campaign.n_flights

    def prepare(self, i: int) -> Path:
        """The log directory of flight ``i``, emptied (a cut-short flight's logs go)."""
        d = self.flight_dir(i)
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        return d

    def add(self, record: dict) -> None:
        """Keep one finished flight (its record), then append its row to flights.csv."""
        atomic_write(self.part(record["flight"]), json.dumps(record, indent=1, default=json_default))
        self.append(row_csv([flat_row(record, self.campaign)], self.columns, header=False, blank_nan=True))

    def records(self) -> list[dict]:
        """The finished flights' records, in flight order."""
        out = []
        for i in sorted(self.finished()):
            out.append(json.loads(self.part(i).read_text()))
        return out

    def assemble(self) -> None:
        """flights.csv = header + the finished flights' rows, in flight order."""
        rows = [flat_row(r, self.campaign) for r in self.records()]
        atomic_write(self.out / "flights.csv", row_csv(rows, self.columns, header=True, blank_nan=True))
