"""Full-loop field flights (``plume-pilot bench --field-flights N``): the wall time, the
real-time ratio (vehicle seconds per wall second) and the CPU of the pilot and of its SITL
for the first ``N`` flights of ``missions/campaign/field.yaml``, each flown as the campaign
flies it (lockstep, the multicopter SITL in a subprocess, the real pilot over loopback UDP).

The flights run one after another in this process, so the pilot's CPU is this process's and
the SITL's its reaped child's (``resource.getrusage``). In lockstep the SITL and the pilot
take turns, so a flight's wall time is about their CPU added, plus the hand-overs."""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from plume_common import resources
from plume_pilot.campaign.flights import fly_full_loop, resolve_sitl_mode
from plume_pilot.campaign.spec import load_campaign


def _cpu_s(who: int) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def bench_field_flights(n_flights: int = 3, seed: int = 9500, campaign: str | Path | None = None) -> dict:
    """Fly campaign flights ``0..n_flights-1`` (world seeds ``seed``..) through the full loop
    and report each figure's median over them (and the real-time ratio's range)."""
    camp = load_campaign(resources.resolve(campaign or "missions/campaign/field.yaml"), seed=seed)
    mode = resolve_sitl_mode(camp.spec.sitl.mode)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n_flights):
            flight = camp.flight(i)
            pilot0, sitl0 = _cpu_s(resource.RUSAGE_SELF), _cpu_s(resource.RUSAGE_CHILDREN)
            t0 = time.monotonic()
            rec = fly_full_loop(flight, Path(tmp) / f"f{i:04d}", mode, camp.spec.sitl.speed, 2.0)
            wall = time.monotonic() - t0
            rows.append(
                {
                    "wall_s": wall,
                    "sim_s": float(rec["sim_s"]),
                    "pilot_cpu_s": _cpu_s(resource.RUSAGE_SELF) - pilot0,
                    "sitl_cpu_s": _cpu_s(resource.RUSAGE_CHILDREN) - sitl0,
                    "outcome": rec["outcome"],
                }
            )
    ratio = [r["sim_s"] / r["wall_s"] for r in rows]
    med = {
        k: float(np.median([r[k] for r in rows])) for k in ("wall_s", "sim_s", "pilot_cpu_s", "sitl_cpu_s")
    }
    return {
        "flights (field campaign 0..N-1)": n_flights,
        "world seeds": f"{seed}..{seed + n_flights - 1}",
        "sitl mode": mode,
        "wall per flight, median (s)": med["wall_s"],
        "vehicle time per flight, median (s)": med["sim_s"],
        "real-time ratio, median (x)": float(np.median(ratio)),
        "real-time ratio, min / max (x)": f"{min(ratio):.1f} / {max(ratio):.1f}",
        "pilot CPU per flight, median (s)": med["pilot_cpu_s"],
        "SITL CPU per flight, median (s)": med["sitl_cpu_s"],
        "CPU per vehicle minute, median (s)": float(
            np.median([(r["pilot_cpu_s"] + r["sitl_cpu_s"]) / r["sim_s"] * 60 for r in rows])
        ),
        "outcomes": ", ".join(r["outcome"] for r in rows),
    }
