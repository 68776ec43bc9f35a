"""A finished campaign's report: ``summary.json``, ``summary.md`` (the full loop beside the
ideal vehicle and the straight-upwind baseline, overall and per grid factor) and figures
(``outcome_map.png``: where each flight ended, over the mean plume of ``report.plume_mean``;
``errors.png``: histograms of the final distance and the source-estimate error). Figures are bare
``matplotlib.figure.Figure``s (Agg canvas, no pyplot)."""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from plume_pilot.campaign.spec import Campaign
from plume_pilot.campaign.store import baseline_kind, kinds, success_key
from plume_pilot.report.tables import BOOTSTRAP_SEED, gain_interval, wilson_interval

ARRIVALS = ("correct", "false", "missed", "none")
_KIND_LABEL = {
    "full": "full loop (SITL)",
    "ideal": "ideal vehicle",
    "upwind": "straight upwind (ideal)",
    "upwind_sitl": "straight upwind (SITL)",
}


def _stats(xs: list[float]) -> dict:
    v = np.array([x for x in xs if isinstance(x, (int, float)) and math.isfinite(x)], dtype=float)
    if not v.size:
        return {"median": None, "p90": None, "n": 0}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "n": int(v.size)}


def _block(recs: list[dict], radii: list[float], arrival_radius_m: float) -> dict:
    """The measures of one kind of flight over ``recs`` (its per-flight records)."""
    n = len(recs)
    arr = Counter(r["arrival"] for r in recs)
    wins = {success_key(r): sum(bool(x["success"].get(success_key(r))) for x in recs) for r in radii}
    return {
        "flights": n,
        "arrival": {a: arr.get(a, 0) for a in ARRIVALS},
        "success": {k: (w / n if n else None) for k, w in wins.items()},
        "success_ci95": {k: wilson_interval(w, n) for k, w in wins.items()},
        f"reached_{success_key(arrival_radius_m)}m": (sum(x["reached"] for x in recs) / n if n else None),
        "final_distance_m": _stats([x["final_distance_m"] for x in recs]),
        "estimate_error_m": _stats([x["estimate_error_m"] for x in recs]),
        "closest_approach_m": _stats([x["closest_approach_m"] for x in recs]),
    }


def paired_difference(records: list[dict], kind: str, radii: list[float]) -> dict:
    """Full-loop success minus ``kind``'s on the flights that flew both (the same worlds),
    with a 95 % bootstrap interval over flights (fixed seed, so the report is reproducible)."""
    both = [r for r in records if "full" in r and kind in r]
    if not both:
        return {success_key(r): {"difference": None, "ci95": None, "flights": 0} for r in radii}
    out = {}
    for r in radii:
        key = success_key(r)
        a = np.array([bool(x["full"]["success"].get(key)) for x in both])
        b = np.array([bool(x[kind]["success"].get(key)) for x in both])
        ci = gain_interval(a, b, np.arange(len(both)), np.random.default_rng(BOOTSTRAP_SEED))
        out[key] = {"difference": float(a.mean() - b.mean()), "ci95": list(ci), "flights": len(both)}
    return out


def summarise(
    campaign: Campaign,
    records: list[dict],
    sitl_mode: str,
    wall_s: float | None = None,
    speed: float | None = None,
) -> dict:
    """summary.json's content."""
    radii = [float(r) for r in campaign.scenario.radii_m]
    ar = campaign.spec.arrival_radius_m
    ks = kinds(campaign)
    blocks = {k: _block([r[k] for r in records if k in r], radii, ar) for k in ks}
    full = blocks["full"]
    fulls = [r["full"] for r in records]
    walls = [f["wall_s"] for f in fulls]
    out: dict = {
        "campaign": campaign.spec.name,
        "flights": len(records),
        "seed": campaign.seed,
        "sitl_mode": sitl_mode,
        # The speed flown (--speed), else the file's.
        "speed": (campaign.spec.sitl.speed if speed is None else speed) if sitl_mode == "speed" else None,
        "pilot_backend": campaign.spec.pilot_backend,
        "arrival_radius_m": ar,
        "arrival": full["arrival"],
        "final_distance_m": full["final_distance_m"],
        "estimate_error_m": full["estimate_error_m"],
        "success": full["success"],
        "ideal_success": blocks["ideal"]["success"],
        "upwind_success": blocks["upwind"]["success"],
        "success_ci95": full["success_ci95"],
        # What the autopilot, wind estimate and sensor cost; and the gain over flying upwind.
        "full_minus_ideal": paired_difference(records, "ideal", radii),
        "full_minus_upwind": paired_difference(records, "upwind", radii),
        **(
            {
                "upwind_sitl_success": blocks["upwind_sitl"]["success"],
                "full_minus_upwind_sitl": paired_difference(records, "upwind_sitl", radii),
            }
            if "upwind_sitl" in ks
            else {}
        ),
        "kinds": blocks,
        "failsafes": dict(Counter(fs for f in fulls for fs in f["failsafes"])),
        "errors": sum(1 for f in fulls if f["error"]),
        # SITL flights that ran on without the pilot somewhere (lockstep): not their seed's alone.
        "lockstep_idle_flights": sum(
            1 for r in records for k in ("full", "upwind_sitl") if k in r and _idled(r[k])
        ),
        "setpoint_rate_hz": _setpoint_rates(fulls),
        "wall_s_per_flight": {**_stats(walls), "mean": float(np.mean(walls)) if walls else None},
        # Wall time of every flight (full loop, ideal, baseline), whichever invocation flew it;
        # and of this invocation (less than the campaign's after a resume).
        "flights_wall_s_total": float(sum(r[k]["wall_s"] for r in records for k in ks if k in r)),
        "invocation_wall_s": wall_s,
        "by": _by_grid(campaign, records, ks, radii, ar),
    }
    return out


def _by_grid(
    campaign: Campaign, records: list[dict], ks: Sequence[str], radii: list[float], ar: float
) -> dict:
    """The blocks of every grid key's values, for the keys the records take two or more of."""
    by = {}
    for key in campaign.grid_keys:
        values = list(dict.fromkeys(r["cell"][key] for r in records))
        if len(values) >= 2:
            by[key] = [_by_value(records, key, v, ks, radii, ar) for v in values]
    return by


def _idled(flight: dict) -> bool:
    steps = flight.get("lockstep_idle_steps", 0)  # absent in runs written before the column
    return isinstance(steps, (int, float)) and steps > 0


def _by_value(
    records: list[dict], key: str, v: object, ks: Sequence[str], radii: list[float], ar: float
) -> dict:
    """Every kind's block over the flights whose grid factor ``key`` is ``v``."""
    return {
        "value": v,
        **{k: _block([r[k] for r in records if r["cell"][key] == v and k in r], radii, ar) for k in ks},
    }


def _setpoint_rates(fulls: list[dict]) -> dict:
    return {
        "mean": _stats([f["setpoint_mean_hz"] for f in fulls]),
        "min_1s": _stats([f["setpoint_min_1s_hz"] for f in fulls]),
        "flights_with_1s_windows_below_10hz": sum(
            1 for f in fulls if (f["setpoint_windows_below_10hz"] or 0) > 0
        ),
    }


def _cell_table(records: list[dict], campaign: Campaign, radius_m: float, base: str) -> list[str]:
    """summary.md's per-cell table at ``radius_m``: the full loop's and the baseline's
    successes (k/n, the full loop's with its Wilson 95 % interval), their mean paired
    difference, the full loop's arrivals and median final distance."""
    key = success_key(radius_m)
    # The factors that vary (a single-valued one only widens the table).
    grid = [g for g in campaign.grid_keys if len({str(r["cell"][g]) for r in records}) > 1]
    cells: dict[tuple, list[dict]] = {}
    for r in records:
        cells.setdefault(tuple(r["cell"][k] for k in grid), []).append(r)
    head = [*grid, "flights", f"full loop r={radius_m:g} m [95 %]", _KIND_LABEL[base], "full - baseline"]
    lines = [
        "| " + " | ".join(head + ["arrival c/f/m/n", "final median (m)"]) + " |",
        "|" + "---|" * (len(head) + 2),
    ]
    for values, rs in cells.items():
        both = [r for r in rs if base in r]
        k = sum(bool(r["full"]["success"].get(key)) for r in rs)
        kb = sum(bool(r[base]["success"].get(key)) for r in both)
        ci = wilson_interval(k, len(rs))
        assert ci is not None  # a cell has at least one flight
        lo, hi = ci
        diff = (
            "-"
            if not both
            else f"{(sum(bool(r['full']['success'].get(key)) for r in both) - kb) / len(both):+.2f}"
        )
        a = Counter(r["full"]["arrival"] for r in rs)
        fd = _stats([r["full"]["final_distance_m"] for r in rs])["median"]
        row = [*(str(v) for v in values), str(len(rs)), f"{k}/{len(rs)} [{lo:.2f}, {hi:.2f}]"]
        row += [
            f"{kb}/{len(both)}" if both else "-",
            diff,
            "/".join(str(a.get(x, 0)) for x in ARRIVALS),
            _f(fd, ".1f"),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


def _diff_cell(d: dict) -> str:
    if d["difference"] is None:
        return "-"
    lo, hi = d["ci95"]
    return f"{d['difference']:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def _ci_cell(rate: float | None, ci: tuple[float, float] | None) -> str:
    return "-" if rate is None or ci is None else f"{rate:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def _row(label: str, b: dict, radii: list[float], ar: float) -> str:
    if not b["flights"]:
        return f"| {label} | 0 |" + " - |" * (len(radii) + 7)
    a = b["arrival"]
    cells = [label, str(b["flights"])]
    cells += [_ci_cell(b["success"][success_key(r)], b["success_ci95"][success_key(r)]) for r in radii]
    cells.append(_f(b[f"reached_{success_key(ar)}m"]))
    cells.append(f"{a['correct']}/{a['false']}/{a['missed']}/{a['none']}")
    fd, ee = b["final_distance_m"], b["estimate_error_m"]
    cells += [_f(fd["median"], ".1f"), _f(fd["p90"], ".1f"), _f(ee["median"], ".1f"), _f(ee["p90"], ".1f")]
    return "| " + " | ".join(cells) + " |"


def _header(first: str, radii: list[float], ar: float) -> list[str]:
    cols = [first, "flights", *[f"success r={r:g} m [95 %]" for r in radii], f"within {ar:g} m"]
    cols += ["arrival correct/false/missed/none", "final dist median", "p90", "est. error median", "p90"]
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def _differences_table(summary: dict, radii: list[float]) -> list[str]:
    lines = [
        "",
        "Paired differences of success on the same worlds (95 % bootstrap interval over flights):",
        "",
        "| difference | " + " | ".join(f"r={r:g} m" for r in radii) + " |",
        "|" + "---|" * (len(radii) + 1),
    ]
    for key, label in (
        ("full_minus_ideal", "full loop - ideal"),
        ("full_minus_upwind", "full loop - upwind (ideal)"),
        ("full_minus_upwind_sitl", "full loop - upwind (SITL)"),
    ):
        if key in summary:
            cells = " | ".join(_diff_cell(summary[key][success_key(r)]) for r in radii)
            lines.append(f"| {label} | {cells} |")
    return lines


def markdown(summary: dict, campaign: Campaign, records: list[dict] | None = None) -> str:
    radii = [float(r) for r in campaign.scenario.radii_m]
    ar = summary["arrival_radius_m"]
    mode = summary["sitl_mode"] + (f" x{summary['speed']:g}" if summary["speed"] else "")
    mode += f", pilot backend {summary.get('pilot_backend', 'pymavlink')}"
    w = summary["wall_s_per_flight"]
    lines = [
        f"# Campaign {summary['campaign']}: {summary['flights']} flights (seeds from {summary['seed']})",
        "",
        f"SITL {mode}. Success r = crossed the source line with |y| <= r (truth); within "
        f"{ar:g} m = closest approach during the search. Arrival: correct = declared and within "
        f"{ar:g} m, false = declared but never within, missed = within but not declared. Final "
        "distance: to the source at the end of the search (m); est. error: the pilot's source "
        "estimate (m). The ideal vehicle and the upwind baseline fly the same world seeds"
        + (
            "; straight upwind (SITL) flies the full loop's vehicle, wind, sensor, sweep and rules "
            "with the upwind strategy."
            if "upwind_sitl" in summary["kinds"]
            else "."
        ),
        "",
        *_header("flight", radii, ar),
    ]
    for k in summary["kinds"]:
        lines.append(_row(_KIND_LABEL[k], summary["kinds"][k], radii, ar))
    lines += _differences_table(summary, radii)
    for key, groups in summary["by"].items():
        lines += ["", f"## By {key}", "", *_header(key, radii, ar)]
        for g in groups:
            for k in summary["kinds"]:
                lines.append(_row(f"{g['value']} {_KIND_LABEL[k]}", g[k], radii, ar))
    if records and len(campaign.cells) > 1:
        base = baseline_kind(summary["kinds"])
        r_max = max(float(r) for r in campaign.scenario.radii_m)
        lines += [
            "",
            f"## By cell (success at r = {r_max:g} m)",
            "",
            *_cell_table(records, campaign, r_max, base),
        ]
    fs = ", ".join(f"{k} x{v}" for k, v in sorted(summary["failsafes"].items())) or "none"
    sp = summary["setpoint_rate_hz"]
    lines += [
        "",
        f"Failsafes (full loop): {fs}. Flights without a connection: {summary['errors']}. "
        f"SITL flights run partly without the pilot (lockstep idle): {summary['lockstep_idle_flights']}.",
        f"Setpoint rate (vehicle time): mean {_f(sp['mean']['median'], '.1f')} Hz median over flights, "
        f"worst 1-s window median {_f(sp['min_1s']['median'], '.0f')}; flights with a 1-s window below "
        f"10 Hz: {sp['flights_with_1s_windows_below_10hz']}.",
        f"Wall time per full-loop flight: median {_f(w['median'], '.1f')} s, mean {_f(w['mean'], '.1f')} s.",
        "",
    ]
    return "\n".join(lines)


def _nan_to_none(o: object) -> object:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_nan_to_none(v) for v in o]
    return o


def write_report(
    out: Path,
    campaign: Campaign,
    records: list[dict],
    sitl_mode: str,
    wall_s: float,
    speed: float | None = None,
) -> dict:
    s = summarise(campaign, records, sitl_mode, wall_s, speed)
    (out / "summary.json").write_text(json.dumps(_nan_to_none(s), indent=2, default=str))
    (out / "summary.md").write_text(markdown(s, campaign, records))
    outcome_map(out / "outcome_map.png", campaign, records)
    error_histograms(out / "errors.png", records)
    return s


# -- figures ------------------------------------------------------------------------------
def outcome_map(png: Path, campaign: Campaign, records: list[dict]) -> None:
    """Final positions (end of the search, plume frame) by arrival class, over the plume."""
    from matplotlib.figure import Figure

    from plume_pilot.report.plume_mean import backdrop

    pts = {
        k: np.array([r[k]["end_plume_xy_m"] for r in records if k in r]).reshape(-1, 2)
        for k in kinds(campaign)
    }
    allxy = np.concatenate([p for p in pts.values() if len(p)] or [np.zeros((1, 2))])
    allxy = allxy[np.all(np.isfinite(allxy), axis=1)]
    if not len(allxy):
        allxy = np.zeros((1, 2))
    x_lim = (min(-3.0, float(allxy[:, 0].min()) - 1), max(10.0, float(allxy[:, 0].max()) + 1))
    y_half = max(4.0, float(np.abs(allxy[:, 1]).max()) + 1)
    fig = Figure(figsize=(9, 4.8))
    ax = fig.subplots()
    # The base scenario's plume: the grid's cells may vary its world (the title says so).
    backdrop(fig, ax, campaign.scenario.world, x_lim, y_half, nx=200, ny=100)
    colours = {"correct": "tab:blue", "false": "tab:red", "missed": "tab:orange", "none": "tab:gray"}
    full = [r["full"] for r in records]
    for a, col in colours.items():
        xy = np.array([f["end_plume_xy_m"] for f in full if f["arrival"] == a]).reshape(-1, 2)
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "o", color=col, ms=6, label=f"full loop: {a} ({len(xy)})")
    if len(pts["ideal"]):
        ax.plot(pts["ideal"][:, 0], pts["ideal"][:, 1], "x", color="k", ms=5, label="ideal vehicle")
    ax.plot(0, 0, "*", color="k", ms=14, label="source", zorder=1.5)
    ax.set_xlabel("x, downwind from the source (m)")
    ax.set_ylabel("y, crosswind (m)")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=7, framealpha=0.7)
    ax.set_title(
        f"campaign {campaign.spec.name}: where the search ended ({len(records)} flights)\n"
        "backdrop: the base scenario's mean plume",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def error_histograms(png: Path, records: list[dict]) -> None:
    """Histograms of the final distance to the source and of the source-estimate error."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    for ax, key, title in zip(
        axes,
        ("final_distance_m", "estimate_error_m"),
        ("distance to the source at the end of the search (m)", "source-estimate error (m)"),
        strict=True,
    ):
        series = {
            _KIND_LABEL[k]: [r[k][key] for r in records if k in r and math.isfinite(r[k][key])]
            for k in _KIND_LABEL
        }
        vals = [v for s in series.values() for v in s]
        if not vals:
            ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
        else:
            bins = np.linspace(0.0, max(vals) * 1.05 + 1e-9, 16)
            for label, s in series.items():
                if s:
                    ax.hist(s, bins=bins, histtype="step", lw=1.5, label=f"{label} ({len(s)})")
            ax.legend(fontsize=7)
        ax.set_xlabel(title)
        ax.set_ylabel("flights")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(
        f"end of the search, {len(records)} worlds: each flown by the full loop, the ideal vehicle "
        "and the straight-upwind baseline",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(png, dpi=110)
