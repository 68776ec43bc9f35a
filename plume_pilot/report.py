"""Tables, figures and REPRODUCTION.md from an experiment's outputs.

Everything here reads what the runner wrote (``flights.csv``, ``parts/*.paths.json``) so a
report can be regenerated from a results directory alone. Figures use matplotlib's Agg
backend (no display), and each PNG has a CSV beside it with exactly the data it plots.

Statistics follow the paper: only fliers that started (met a puff) count; the success rate
of a group is successful / started flights; its error bar is the SD over fields of the
per-field success rate; Table 1 metrics are over the flights successful at the largest
radius (the paper's Fig. 6 population, R = 0.25 m).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TI_KEY = "wind.turbulence_intensity"
MEANDER_KEY = "wind.meander_amplitude_m_s"
GUST_KEY = "wind.gust_amplitude"
COUNTER_KEY = "navigator.counter_s"
TABLE_TI = (0.05, 0.15, 0.30)
METRICS = (
    ("trajectory_length_m", "Trajectory length (m)"),
    ("flight_time_s", "Total flight time (s)"),
    ("search_time_s", "Search time (s)"),
    ("lateral_deviation", "Transverse deviation (-)"),
    ("search_cycles", "# search cycles"),
    ("counter_turns", "# counter-turns"),
)
# Liberzon et al. (2018), Table 1: (mean, SD) per TI; counter-turns have no SD.
PAPER_TABLE1 = {
    "trajectory_length_m": {0.05: (9.68, 1.82), 0.15: (10.14, 2.17), 0.30: (9.88, 2.14)},
    "flight_time_s": {0.05: (73.37, 25.62), 0.15: (64.44, 22.46), 0.30: (51.59, 18.79)},
    "search_time_s": {0.05: (14.13, 6.05), 0.15: (18.03, 5.94), 0.30: (22.86, 4.95)},
    "lateral_deviation": {0.05: (2.53, 1.55), 0.15: (5.03, 3.01), 0.30: (4.08, 3.05)},
    "search_cycles": {0.05: (26.39, 11.25), 0.15: (25.09, 8.73), 0.30: (16.78, 4.97)},
    "counter_turns": {0.05: (28.49, None), 0.15: (17.74, None), 0.30: (13.28, None)},
}
FIG_NAMES = {
    TI_KEY: ("fig5_success_vs_ti", "turbulence intensity TI (-)"),
    MEANDER_KEY: ("fig7a_success_vs_meandering", "meandering amplitude A_m (m/s)"),
    GUST_KEY: ("fig7b_success_vs_gusts", "gust amplitude (fraction of U)"),
    COUNTER_KEY: ("fig8_success_vs_internal_counter", "internal counter (s); 0 = t_c strategy"),
}


# -- reading ------------------------------------------------------------------------------------
def read_flights(path: str | Path) -> dict[str, np.ndarray]:
    """flights.csv -> column name -> array (bools and numbers parsed, strings kept)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        vals = [r[j] for r in body]
        if vals and all(v in ("True", "False") for v in vals):
            cols[name] = np.array([v == "True" for v in vals], dtype=bool)
            continue
        try:
            cols[name] = np.array(
                [int(v) for v in vals], dtype=np.int64 if name != "field_seed" else np.uint64
            )
            continue
        except ValueError:
            pass
        try:
            cols[name] = np.array([float(v) for v in vals])
        except ValueError:
            cols[name] = np.array(vals, dtype=object)
    return cols


def _num(v: Any) -> float | None:
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


# -- summary ------------------------------------------------------------------------------------
def _mean_sd(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "sd": None, "n": 0}
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0, "n": int(x.size)}


def summarise(flights: dict[str, np.ndarray], groups_cfg: list[dict], radii: list[float]) -> list[dict]:
    """One entry per (group, radius): success rate, SD over fields, counts, Table 1 metrics."""
    out = []
    for g in groups_cfg:
        sel = flights["group"] == g["group"]
        started = flights["started"] & sel
        n_started = int(started.sum())
        fields = np.unique(flights["field"][sel])
        for r in radii:
            col = flights[f"success_r{r:g}m"]
            per_field = []
            for f in fields:
                m = started & (flights["field"] == f)
                if m.any():
                    per_field.append(float(col[m].mean()))
            ok = started & col
            entry = {
                "group": g["group"],
                "params": g["params"],
                "reference": g["reference"],
                "radius_m": r,
                "success_rate": float(col[started].mean()) if n_started else None,
                "success_sd": float(np.std(per_field, ddof=1)) if len(per_field) > 1 else 0.0,
                "success_field_rates": per_field,
                "n_fields": int(fields.size),
                "n_fliers": int(sel.sum()),
                "n_flights": n_started,
                "n_never_started": int((sel & ~flights["started"]).sum()),
                "n_success": int(ok.sum()),
                # The paper's "fly upwind after the first detection" navigator succeeds exactly
                # when the flier started within R of the source line: the rate to beat.
                "straight_upwind_baseline": (
                    float((np.abs(flights["y0_m"][started]) <= r).mean()) if n_started else None
                ),
                "n_crossed": int((started & flights["crossed"]).sum()),
                "n_not_crossed_by_time_limit": int((started & ~flights["crossed"]).sum()),
                "metrics": {k: _mean_sd(flights[k][ok]) for k, _ in METRICS},
            }
            for key, val in g["params"].items():
                if key == TI_KEY:
                    entry["ti"] = val
            out.append(entry)
    return out


def _entries(summary: dict, radius: float) -> list[dict]:
    return [e for e in summary["groups"] if math.isclose(e["radius_m"], radius)]


def _value(e: dict, key: str) -> float | None:
    return _num(e["params"].get(key))


def _swept_at_largest_radius(summary: dict, key: str) -> tuple[float, list[dict]]:
    """(largest radius, its groups that have a success rate, sorted by ``key``)."""
    rmax = max(summary["config"]["experiment"]["radii_m"])
    es = [e for e in _entries(summary, rmax) if e["success_rate"] is not None]
    return rmax, sorted(es, key=lambda e: _value(e, key))


def _sweep_key(summary: dict) -> str | None:
    keys = list(summary["config"]["experiment"]["sweep"])
    return keys[0] if keys else None


# -- Table 1 ----------------------------------------------------------------------------------
def table1_columns(summary: dict) -> list[tuple[str, dict]]:
    """(label, entry) columns: TI 0.05/0.15/0.30 when swept, else every group; R = max radius."""
    r = max(summary["config"]["experiment"]["radii_m"])
    entries = _entries(summary, r)
    tis = [e for e in entries if _value(e, TI_KEY) is not None]
    if tis:
        cols = []
        for ti in TABLE_TI:
            match = [e for e in tis if math.isclose(_value(e, TI_KEY), ti, abs_tol=1e-9)]
            if match:
                cols.append((f"{ti:g}", match[0]))
        if cols:
            return cols
    return [(_label(e), e) for e in entries]


def _label(e: dict) -> str:
    if not e["params"]:
        return "defaults"
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in e["params"].items())


def _f(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def write_table1(out: Path, summary: dict) -> list[tuple[str, dict]]:
    cols = table1_columns(summary)
    r = max(summary["config"]["experiment"]["radii_m"])
    head = "| Parameter | " + " | ".join(f"{c} <x> | {c} S_x" for c, _ in cols) + " |"
    lines = [
        f"Table 1 (measured): successful flights at R = {r:g} m; <x> mean, S_x SD.",
        "",
        head,
        "|" + "---|" * (1 + 2 * len(cols)),
    ]
    with open(out / "table1.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["parameter", "column", "mean", "sd", "n"])
        for key, name in METRICS:
            cells = []
            for c, e in cols:
                m = e["metrics"][key]
                cells += [_f(m["mean"]), _f(m["sd"])]
                w.writerow([key, c, m["mean"], m["sd"], m["n"]])
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        for label, key in (
            ("n flights (started)", "n_flights"),
            ("n never started", "n_never_started"),
            (f"success rate R={r:g} m", "success_rate"),
        ):
            vals = [e[key] for _, e in cols]
            for (c, _), v in zip(cols, vals, strict=True):
                w.writerow([key, c, v, "", ""])
            cells = [_f(v, 3) if isinstance(v, float) or v is None else str(v) for v in vals]
            lines.append(f"| {label} | " + " | ".join(f"{c} | " for c in cells) + " |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")
    return cols


# -- figures ------------------------------------------------------------------------------------
def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def fig_velocity_field(out: Path, snap: dict, label: str) -> None:
    rows = [
        ["wind", x, y, u, v, ""]
        for x, y, u, v in zip(snap["grid_x_m"], snap["grid_y_m"], snap["u_m_s"], snap["v_m_s"], strict=True)
    ]
    rows += [
        ["puff", x, y, "", "", s]
        for x, y, s in zip(snap["puff_x_m"], snap["puff_y_m"], snap["puff_sigma_h_m"], strict=True)
    ]
    _write_csv(out / "fig2_velocity_field.csv", ["kind", "x_m", "y_m", "u_m_s", "v_m_s", "sigma_h_m"], rows)
    fig, ax = plt.subplots(figsize=(9, 3.6))
    ax.quiver(
        snap["grid_x_m"],
        snap["grid_y_m"],
        snap["u_m_s"],
        snap["v_m_s"],
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.002,
        color="0.4",
    )
    px, py = np.asarray(snap["puff_x_m"]), np.asarray(snap["puff_y_m"])
    inside = (px <= 41) & (np.abs(py) <= 3.5)
    ax.scatter(px[inside], py[inside], s=30, facecolors="none", edgecolors="C3", label="puff centres")
    ax.plot([0], [0], "k*", ms=10, label="source")
    ax.set_xlim(-1, 41)
    ax.set_ylim(-3.5, 3.5)
    ax.set_xlabel("x (m), downwind")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"Fig. 2: instantaneous wind (arrows; 1 m/s = 1 m) and puff centres at t = {snap['t_s']:.0f} s\n"
        f"{label}",
        fontsize=10,
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig2_velocity_field.png", dpi=120)
    plt.close(fig)


def load_paths(out: Path, batches_of_group: dict[int, list[int]]) -> dict[int, list[dict]]:
    res: dict[int, list[dict]] = {}
    for g, bs in batches_of_group.items():
        res[g] = []
        for b in bs:
            p = out / "parts" / f"b{b:04d}.paths.json"
            if p.exists():
                res[g] += json.loads(p.read_text())
    return res


def fig_paths(out: Path, summary: dict, paths: dict[int, list[dict]], radius: float) -> None:
    cols = [c for c in table1_columns(summary) if _value(c[1], TI_KEY) is not None]
    if not cols:
        return
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    rows = []
    for ax, (lab, e), tag in zip(axes.flat[:3], cols, "abc", strict=False):
        for p in paths.get(e["group"], []):
            ax.plot(p["x_m"], p["y_m"], lw=0.8, color="C2" if p["success"] else "C1")
            ax.plot(p["x_m"][0], p["y_m"][0], "k.", ms=4)
            rows += [
                [tag, lab, p["flier"], t, x, y, "path", ""]
                for t, x, y in zip(p["t_s"], p["x_m"], p["y_m"], strict=True)
            ]
        ax.add_patch(plt.Circle((0, 0), radius, fill=False, color="k", ls="--"))
        ax.axvline(0, color="k", lw=0.5)
        ax.set_title(
            f"({tag}) TI = {lab}: {len(paths.get(e['group'], []))} paths (green: success R={radius:g} m)",
            fontsize=9,
        )
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    # (d) one path with its detection points, numbered: the middle TI's first successful path.
    ax = axes.flat[3]
    mid = cols[len(cols) // 2]
    cand = paths.get(mid[1]["group"], [])
    pick = next((p for p in cand if p["success"]), cand[0] if cand else None)
    if pick is not None:
        ax.plot(pick["x_m"], pick["y_m"], lw=0.9, color="C0")
        ax.plot(pick["detect_x_m"], pick["detect_y_m"], "o", ms=4, mfc="none", color="C3")
        for i, (x, y) in enumerate(zip(pick["detect_x_m"], pick["detect_y_m"], strict=True)):
            ax.annotate(str(i + 1), (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
            rows.append(["d", mid[0], pick["flier"], "", x, y, "detection", i + 1])
        rows += [
            ["d", mid[0], pick["flier"], t, x, y, "path", ""]
            for t, x, y in zip(pick["t_s"], pick["x_m"], pick["y_m"], strict=True)
        ]
        ax.set_title(f"(d) TI = {mid[0]}: one path, detection onsets numbered", fontsize=9)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle("Fig. 4: typical paths (wind blows to +x; source at origin)")
    fig.tight_layout()
    fig.savefig(out / "fig4_paths.png", dpi=120)
    plt.close(fig)
    _write_csv(
        out / "fig4_paths.csv", ["panel", "ti", "flier", "t_s", "x_m", "y_m", "kind", "detection_no"], rows
    )


def success_series(
    summary: dict, key: str
) -> dict[float, list[tuple[float, float, float, float | None, bool]]]:
    """radius -> [(x, success, sd, straight-upwind baseline, is_reference)] sorted by x; the
    reference group (if any) is placed at x = 0."""
    res = {}
    for r in summary["config"]["experiment"]["radii_m"]:
        pts = []
        for e in _entries(summary, r):
            x = 0.0 if e["reference"] else _value(e, key)
            if x is not None and e["success_rate"] is not None:
                pts.append(
                    (
                        x,
                        e["success_rate"],
                        e["success_sd"],
                        e.get("straight_upwind_baseline"),
                        bool(e["reference"]),
                    )
                )
        res[r] = sorted(pts)
    return res


def fig_success(out: Path, summary: dict, key: str, ax: Any = None, write: bool = True) -> str:
    name, xlabel = FIG_NAMES.get(key, (f"success_vs_{key.split('.')[-1]}", key))
    series = success_series(summary, key)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6, 4.2))
    rows = []
    xs_all = [p[0] for pts in series.values() for p in pts]
    span = (max(xs_all) - min(xs_all)) if xs_all else 0.0
    for i, (r, pts) in enumerate(series.items()):
        if not pts:
            continue
        color = f"C{i}"
        off = (i - 1) * 0.012 * (span or 1.0)
        sweep = [p for p in pts if not p[4]]
        ref = [p for p in pts if p[4]]
        if sweep:
            x, y, sd = (np.array([p[j] for p in sweep]) for j in range(3))
            ax.errorbar(
                x + off, y, yerr=sd, marker="os^"[i % 3], capsize=3, color=color, label=f"R = {r:g} m"
            )
            base = [(p[0], p[3]) for p in sweep if p[3] is not None]
            if base:
                bx, by = zip(*base, strict=True)
                ax.plot(bx, by, ls=":", color=color, alpha=0.7, lw=1)
        for p in ref:
            ax.errorbar(
                [p[0] + off], [p[1]], yerr=[p[2]], marker="*", ms=11, capsize=3, color=color, ls="none"
            )
        rows += [[r, p[0], p[1], p[2], p[3], p[4]] for p in pts]
    if any(p[3] is not None for pts in series.values() for p in pts):
        ax.plot([], [], ls=":", color="0.3", label="straight-upwind baseline (|y0| <= R)")
    if key == COUNTER_KEY:
        ax.axvline(0, color="0.7", lw=0.8)
        ax.plot([], [], "*", color="0.3", ms=10, ls="none", label="t_c strategy (reference, at 0)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (started flights)")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    if rows:
        ax.legend(fontsize=8)
    if write:
        _write_csv(
            out / f"{name}.csv",
            [
                "radius_m",
                key,
                "success_rate",
                "success_sd_over_fields",
                "straight_upwind_baseline",
                "reference",
            ],
            rows,
        )
    if own:
        ax.set_title(
            f"{name.split('_')[0].replace('fig', 'Fig. ')}: success, error bars = SD over fields", fontsize=10
        )
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=120)
        plt.close(fig)
    return name


def fig_success_grid(out: Path, summary: dict, keys: list[str], radius: float) -> str:
    """Success vs the first swept key, one line per combination of the others, at one radius.

    A multi-key sweep cannot share :func:`fig_success`'s one-line-per-radius layout: the
    points at one x would belong to different values of the other keys."""
    x_key, others = keys[0], keys[1:]
    name = f"success_vs_{x_key.split('.')[-1]}"
    lines: dict[tuple, list[tuple[float, float, float, float | None]]] = {}
    for e in _entries(summary, radius):
        x = _value(e, x_key)
        if x is None or e["success_rate"] is None or e["reference"]:
            continue
        label = tuple(e["params"].get(k) for k in others)
        lines.setdefault(label, []).append(
            (x, e["success_rate"], e["success_sd"], e.get("straight_upwind_baseline")))
    fig, ax = plt.subplots(figsize=(6, 4.2))
    rows = []
    for i, (label, pts) in enumerate(sorted(lines.items(), key=lambda kv: str(kv[0]))):
        pts.sort()
        x, y, sd = (np.array([p[j] for p in pts]) for j in range(3))
        text = ", ".join(f"{k.split('.')[-1]} = {v:g}" for k, v in zip(others, label, strict=True))
        ax.errorbar(x, y, yerr=sd, marker="os^dv"[i % 5], capsize=3, color=f"C{i}", label=text)
        base = [(p[0], p[3]) for p in pts if p[3] is not None]
        if base:
            bx, by = zip(*base, strict=True)
            ax.plot(bx, by, ls=":", color=f"C{i}", alpha=0.7, lw=1)
        rows += [[*label, p[0], p[1], p[2], p[3]] for p in pts]
    ax.plot([], [], ls=":", color="0.3", label="straight-upwind baseline (|y0| <= R)")
    ax.set_xlabel(x_key)
    ax.set_ylabel(f"success rate at R = {radius:g} m (started flights)")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("success, error bars = SD over fields", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=120)
    plt.close(fig)
    _write_csv(out / f"{name}.csv",
               [*others, x_key, "success_rate", "success_sd_over_fields", "straight_upwind_baseline"], rows)
    return name


def fig_lateral_pdf(out: Path, summary: dict, flights: dict[str, np.ndarray], radius: float) -> None:
    entries = [e for e in _entries(summary, radius) if _value(e, TI_KEY) is not None]
    if not entries:
        return
    col = flights[f"success_r{radius:g}m"]
    allv = flights["lateral_deviation"][col & flights["started"] & np.isfinite(flights["lateral_deviation"])]
    if allv.size == 0:
        return
    bins = np.linspace(0, np.percentile(allv, 99), 31)
    fig, ax = plt.subplots(figsize=(8.2, 4.5))
    rows, stats = [], []
    for e in entries:
        ti = _value(e, TI_KEY)
        v = flights["lateral_deviation"][(flights["group"] == e["group"]) & col & flights["started"]]
        v = v[np.isfinite(v)]
        if v.size == 0:
            continue
        dens, edges = np.histogram(v, bins=bins, density=True)
        ax.plot(0.5 * (edges[1:] + edges[:-1]), dens, label=f"TI = {ti:g}")
        rows += [[ti, a, b, d] for a, b, d in zip(edges[:-1], edges[1:], dens, strict=True)]
        stats.append((ti, float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, v.size))
    ax.set_xlabel("lateral deviation (-)")
    ax.set_ylabel("PDF")
    ax.set_title(f"Fig. 6: lateral deviation of flights successful at R = {radius:g} m", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ins = ax.inset_axes([0.55, 0.5, 0.42, 0.45])
    st = np.array(stats)
    ins.errorbar(st[:, 0], st[:, 1], yerr=st[:, 2], marker="o", capsize=2, label="mean")
    ins.plot(st[:, 0], st[:, 2], "s--", ms=3, label="SD")
    ins.set_xlabel("TI", fontsize=7)
    ins.tick_params(labelsize=6)
    ins.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "fig6_lateral_deviation_pdf.png", dpi=120)
    plt.close(fig)
    _write_csv(out / "fig6_lateral_deviation_pdf.csv", ["ti", "bin_left", "bin_right", "pdf"], rows)
    _write_csv(out / "fig6_lateral_deviation_stats.csv", ["ti", "mean", "sd", "n"], [list(s) for s in stats])


# -- conclusions ---------------------------------------------------------------------------------
def _se(e: dict) -> float:
    return e["success_sd"] / math.sqrt(max(e["n_fields"], 1))


def conclusions(summaries: dict[str, dict]) -> list[tuple[str, str, str]]:
    """(paper's claim, measured numbers, verdict) for each claim the runs can test.

    Criteria are fixed here, before looking at results: a difference "exists" when it is
    larger than twice its standard error (SD over fields / sqrt(n_fields), combined).
    """
    out = []
    ti = next((s for s in summaries.values() if _sweep_key(s) == TI_KEY), None)
    if ti is not None:
        radii = ti["config"]["experiment"]["radii_m"]
        rmax = max(radii)
        es = sorted(_entries(ti, rmax), key=lambda e: _value(e, TI_KEY))
        rates = [e["success_rate"] for e in es if e["success_rate"] is not None]
        mean = float(np.mean(rates)) if rates else float("nan")
        meas = ", ".join(
            f"TI {_value(e, TI_KEY):g}: {e['success_rate']:.2f}"
            + (
                f" (baseline {e['straight_upwind_baseline']:.2f})"
                if e.get("straight_upwind_baseline") is not None
                else ""
            )
            for e in es
            if e["success_rate"] is not None
        )
        out.append(
            (
                "Success is about 80 % (R = 0.25 m, all TI).",
                f"R = {rmax:g} m: {meas}; mean {mean:.2f}. Criterion: mean within 0.70-0.90.",
                "holds" if 0.70 <= mean <= 0.90 else "does not hold",
            )
        )
        held, parts = [], []
        for r in radii:
            es = sorted(_entries(ti, r), key=lambda e: _value(e, TI_KEY))
            es = [e for e in es if e["success_rate"] is not None]
            if len(es) < 2:
                continue
            x = np.array([_value(e, TI_KEY) for e in es])
            y = np.array([e["success_rate"] for e in es])
            slope = float(np.polyfit(x, y, 1)[0])
            lo, hi = es[0], es[-1]
            diff = lo["success_rate"] - hi["success_rate"]
            se = math.hypot(_se(lo), _se(hi))
            ok = slope < 0 and diff > 2 * se
            held.append(ok)
            parts.append(
                f"R={r:g}: {lo['success_rate']:.2f} -> {hi['success_rate']:.2f} "
                f"(drop {diff:+.2f}, 2SE {2 * se:.2f}, slope {slope:+.2f}/TI)"
            )
        out.append(
            (
                "Success decreases with turbulence intensity at every radius.",
                "; ".join(parts) + ". Criterion: negative slope and drop TI-min -> TI-max > 2 SE.",
                "holds" if held and all(held) else ("partly holds" if any(held) else "does not hold"),
            )
        )
        cols = [(lab, e) for lab, e in table1_columns(ti) if _value(e, TI_KEY) is not None]
        if len(cols) >= 2:
            verdicts, parts = [], []
            for key in ("counter_turns", "search_cycles"):
                m = [e["metrics"][key]["mean"] for _, e in cols]
                if any(v is None for v in m):
                    continue
                dec = all(a > b for a, b in zip(m, m[1:], strict=False))
                verdicts.append(dec)
                parts.append(f"{key}: " + " -> ".join(f"{v:.1f}" for v in m))
            out.append(
                (
                    "Counter-turns and search cycles fall with turbulence (Table 1).",
                    "; ".join(parts) + f" (TI {', '.join(c for c, _ in cols)}). "
                    "Criterion: strictly decreasing means.",
                    "holds"
                    if verdicts and all(verdicts)
                    else ("partly holds" if any(verdicts) else "does not hold"),
                )
            )
        es = sorted(
            [
                e
                for e in _entries(ti, rmax)
                if e["success_rate"] is not None and e.get("straight_upwind_baseline")
            ],
            key=lambda e: _value(e, TI_KEY),
        )
        if es:
            # SE of (success - baseline) is taken as the success SE alone: the baseline is a
            # property of the same started fliers.
            wins = [e for e in es if e["success_rate"] - e["straight_upwind_baseline"] > 2 * _se(e)]
            out.append(
                (
                    "(Implied) The strategy beats flying straight upwind after the first detection.",
                    f"R = {rmax:g} m, success - baseline: "
                    + ", ".join(
                        f"TI {_value(e, TI_KEY):g}: {e['success_rate'] - e['straight_upwind_baseline']:+.2f}"
                        for e in es
                    )
                    + f". Better by > 2 SE at {len(wins)} of {len(es)} levels.",
                    "holds" if len(wins) == len(es) else ("partly holds" if wins else "does not hold"),
                )
            )
    me = next((s for s in summaries.values() if _sweep_key(s) == MEANDER_KEY), None)
    gu = next((s for s in summaries.values() if _sweep_key(s) == GUST_KEY), None)
    me_drop = None
    if me is not None:
        rmax, es = _swept_at_largest_radius(me, MEANDER_KEY)
        if len(es) >= 2:
            lo, hi = es[0], es[-1]
            me_drop = lo["success_rate"] - hi["success_rate"]
            se = math.hypot(_se(lo), _se(hi))
            # An intermediate amplitude clearly above no meandering makes the effect non-monotonic.
            bumps = [
                e
                for e in es[1:-1]
                if e["success_rate"] - lo["success_rate"] > 2 * math.hypot(_se(lo), _se(e))
            ]
            verdict = "does not hold" if me_drop <= 2 * se else ("partly holds" if bumps else "holds")
            out.append(
                (
                    "Meandering lowers success.",
                    f"R = {rmax:g} m: "
                    + ", ".join(f"A_m {_value(e, MEANDER_KEY):g}: {e['success_rate']:.2f}" for e in es)
                    + f". Drop at the largest amplitude {me_drop:+.2f} (2SE {2 * se:.2f})"
                    + (
                        "; but higher than without meandering at A_m "
                        + ", ".join(f"{_value(e, MEANDER_KEY):g}" for e in bumps)
                        if bumps
                        else ""
                    )
                    + ". Criterion: drop > 2 SE (holds), and no intermediate amplitude above "
                    "no meandering by > 2 SE (else partly holds).",
                    verdict,
                )
            )
    if gu is not None:
        rmax, es = _swept_at_largest_radius(gu, GUST_KEY)
        if len(es) >= 2:
            base = es[0]["success_rate"]
            dev = max(abs(e["success_rate"] - base) for e in es)
            x = np.array([_value(e, GUST_KEY) for e in es])
            y = np.array([e["success_rate"] for e in es])
            # Trend over the swept range from a straight-line fit: single levels scatter by
            # the sampling noise (2 SE of a difference is ~0.04 with 10 fields x 100 fliers).
            trend = float(np.polyfit(x, y, 1)[0] * np.ptp(x))
            small = abs(trend) <= 0.05 and (me_drop is None or abs(trend) < me_drop)
            out.append(
                (
                    "Gusts barely matter.",
                    f"R = {rmax:g} m: "
                    + ", ".join(f"gust {_value(e, GUST_KEY):g}: {e['success_rate']:.2f}" for e in es)
                    + f". Fitted trend over the range {trend:+.2f}; largest single change {dev:.2f}"
                    + (f"; meandering's drop {me_drop:+.2f}" if me_drop is not None else "")
                    + ". Criterion: |trend| <= 0.05 and below meandering's drop.",
                    "holds" if small else "does not hold",
                )
            )
    ic = next((s for s in summaries.values() if _sweep_key(s) == COUNTER_KEY), None)
    if ic is not None:
        rmax = max(ic["config"]["experiment"]["radii_m"])
        es = [e for e in _entries(ic, rmax) if e["success_rate"] is not None]
        ref = next((e for e in es if e["reference"]), None)
        cs = sorted([e for e in es if not e["reference"]], key=lambda e: _value(e, COUNTER_KEY))
        if ref is not None and cs:
            best = max(cs, key=lambda e: e["success_rate"])
            spread = best["success_rate"] - min(e["success_rate"] for e in cs)
            se = math.hypot(_se(ref), _se(best))
            not_beaten = ref["success_rate"] >= best["success_rate"] - 2 * se
            sensitive = spread > 0.10
            out.append(
                (
                    "The internal counter is less robust than t_c.",
                    f"R = {rmax:g} m: t_c {ref['success_rate']:.2f}; counters "
                    + ", ".join(f"{_value(e, COUNTER_KEY):g} s: {e['success_rate']:.2f}" for e in cs)
                    + f". Best counter {best['success_rate']:.2f} (2SE {2 * se:.2f}); spread over counters "
                    f"{spread:.2f}. Criterion: no counter beats t_c by > 2 SE, and success varies by > 0.10 "
                    "with the counter value.",
                    "holds"
                    if (not_beaten and sensitive)
                    else ("partly holds" if (not_beaten or sensitive) else "does not hold"),
                )
            )
    return out


def reproduction_md(summaries: dict[str, dict], figures: list[str]) -> str:
    lines = [
        "# Reproduction of Liberzon et al. (2018)",
        "",
        "Generated by `plume-pilot experiment` from the results in this directory; do not edit.",
        "",
    ]
    for name, s in summaries.items():
        tot = sum(
            e["n_fliers"] for e in s["groups"] if math.isclose(e["radius_m"], s["groups"][0]["radius_m"])
        )
        lines.append(
            f"- `{name}`: seed {s['seed']}, {len(s['config']['groups'])} groups, {tot} fliers, "
            f"wall time of the last invocation {s.get('wall_time_s', float('nan')):.1f} s, "
            f"batch compute time {s.get('compute_s', float('nan')):.1f} s (all batches, summed over workers)"
        )
    ti = next((s for s in summaries.values() if _sweep_key(s) == TI_KEY), None)
    if ti is not None:
        cols = [(c, e) for c, e in table1_columns(ti) if _value(e, TI_KEY) is not None]
        r = max(ti["config"]["experiment"]["radii_m"])
        lines += [
            "",
            "## Table 1: ours beside the paper's",
            "",
            f"Ours: flights successful at R = {r:g} m. Each cell: ours mean (SD) / paper mean (SD).",
            "",
            "| Parameter | " + " | ".join(f"TI {c}" for c, _ in cols) + " |",
            "|" + "---|" * (1 + len(cols)),
        ]
        for key, name in METRICS:
            cells = []
            for c, e in cols:
                m = e["metrics"][key]
                p = PAPER_TABLE1[key].get(float(c))
                ps = "-" if p is None else (f"{p[0]:.2f}" + (f" ({p[1]:.2f})" if p[1] is not None else ""))
                cells.append(f"{_f(m['mean'])} ({_f(m['sd'])}) / {ps}")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "## Fig. 5: success rate vs turbulence intensity (SD over fields)",
            "",
            "Each cell: success rate of started flights ± SD over fields (in brackets: the straight-"
            "upwind baseline, the share of started fliers that began within R of the source line, "
            "i.e. the success of a navigator that only flies upwind). Paper: about 0.8, decreasing "
            "with TI, lowest at R = 0.15 m.",
            "",
            "| TI | "
            + " | ".join(f"R = {rr:g} m" for rr in ti["config"]["experiment"]["radii_m"])
            + " | started | never started |",
            "|" + "---|" * (3 + len(ti["config"]["experiment"]["radii_m"])),
        ]
        series = success_series(ti, TI_KEY)
        xs = sorted({p[0] for pts in series.values() for p in pts})
        for x in xs:
            cells = []
            for _rr, pts in series.items():
                p = next((q for q in pts if q[0] == x), None)
                cells.append(
                    "-"
                    if p is None
                    else f"{p[1]:.3f} ± {p[2]:.3f}" + (f" ({p[3]:.3f})" if p[3] is not None else "")
                )
            e = next(e for e in _entries(ti, r) if _value(e, TI_KEY) == x)
            lines.append(
                f"| {x:g} | " + " | ".join(cells) + f" | {e['n_flights']} | {e['n_never_started']} |"
            )
    lines += [
        "",
        "## The paper's conclusions, measured",
        "",
        "| Claim | Measured | Verdict |",
        "|---|---|---|",
    ]
    concl = conclusions(summaries)
    for claim, meas, verdict in concl:
        lines.append(f"| {claim} | {meas} | **{verdict}** |")
    if not concl:
        lines.append("| (none of the paper's claims is tested by this experiment alone) | | |")
    tested = {c[0] for c in concl}
    missing = [
        c
        for c in (
            "Success is about 80 % (R = 0.25 m, all TI).",
            "Meandering lowers success.",
            "Gusts barely matter.",
            "The internal counter is less robust than t_c.",
        )
        if c not in tested
    ]
    if missing:
        lines += [
            "",
            "Not tested here (run the other files in missions/paper/ into one --out): " + "; ".join(missing),
        ]
    lines += ["", "## Figures", ""] + [f"- [{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


# -- entry points ------------------------------------------------------------------------------
def write_experiment_outputs(
    out: Path,
    spec: Any,
    groups: list,
    cfg: dict,
    snap: dict,
    wall_time_s: float | None = None,
    compute_s: float | None = None,
) -> dict:
    """summary.json, table1.md/csv, figures + CSVs and REPRODUCTION.md for one experiment."""
    out = Path(out)
    flights = read_flights(out / "flights.csv")
    radii = list(cfg["experiment"]["radii_m"])
    summary = {
        "experiment": spec.name,
        "seed": cfg["seed"],
        "config": cfg,
        "groups": summarise(flights, cfg["groups"], radii),
    }
    # wall_time_s: this invocation (a --resume only counts its own part); compute_s: the
    # summed worker time of every batch, whichever invocation ran it.
    if wall_time_s is not None:
        summary["wall_time_s"] = wall_time_s
    if compute_s is not None and math.isfinite(compute_s):
        summary["compute_s"] = compute_s
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=str))
    write_table1(out, summary)
    figures = []
    snap_g = next((g for g in groups if g.index == snap.get("group", -1)), None)
    fig_velocity_field(out, snap, snap_g.label if snap_g else "")
    figures.append("fig2_velocity_field.png")
    key = _sweep_key(summary)
    rmax = max(radii)
    sweep_keys = list(summary["config"]["experiment"]["sweep"])
    if len(sweep_keys) > 1:
        figures.append(fig_success_grid(out, summary, sweep_keys, rmax) + ".png")
    elif key is not None:
        figures.append(fig_success(out, summary, key) + ".png")
    if key == TI_KEY:
        from plume_pilot.experiment import make_batches

        nb: dict[int, list[int]] = {}
        for b in make_batches(spec, groups):
            nb.setdefault(b.group, []).append(b.index)
        fig_paths(out, summary, load_paths(out, nb), rmax)
        figures.append("fig4_paths.png")
        fig_lateral_pdf(out, summary, flights, rmax)
        figures.append("fig6_lateral_deviation_pdf.png")
    (out / "REPRODUCTION.md").write_text(reproduction_md({spec.name: summary}, figures))
    return summary


def write_combined(out: Path, dirs: list[Path]) -> None:
    """DIR/REPRODUCTION.md over several experiments, and Fig. 7 (meandering | gusts)."""
    summaries = {}
    for d in dirs:
        p = Path(d) / "summary.json"
        if p.exists():
            s = json.loads(p.read_text())
            summaries[s["experiment"]] = s
    figures = []
    me = next((s for s in summaries.values() if _sweep_key(s) == MEANDER_KEY), None)
    gu = next((s for s in summaries.values() if _sweep_key(s) == GUST_KEY), None)
    if me is not None and gu is not None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        fig_success(out, me, MEANDER_KEY, ax=axes[0], write=False)
        fig_success(out, gu, GUST_KEY, ax=axes[1], write=False)
        axes[0].set_title("(a) meandering", fontsize=10)
        axes[1].set_title("(b) gusts", fontsize=10)
        fig.suptitle("Fig. 7: success vs meandering and vs gusts (error bars = SD over fields)")
        fig.tight_layout()
        fig.savefig(out / "fig7_meandering_gusts.png", dpi=120)
        plt.close(fig)
        rows = []
        for panel, s, key in (("a", me, MEANDER_KEY), ("b", gu, GUST_KEY)):
            for r, pts in success_series(s, key).items():
                rows += [[panel, key, r, p[0], p[1], p[2], p[3]] for p in pts]
        _write_csv(
            out / "fig7_meandering_gusts.csv",
            [
                "panel",
                "parameter",
                "radius_m",
                "value",
                "success_rate",
                "success_sd_over_fields",
                "straight_upwind_baseline",
            ],
            rows,
        )
        figures.append("fig7_meandering_gusts.png")
    for name in summaries:
        d = next(
            Path(x) for x in dirs if json.loads((Path(x) / "summary.json").read_text())["experiment"] == name
        )
        for png in sorted(d.glob("fig*.png")):
            figures.append(str(png.relative_to(out)))
    (Path(out) / "REPRODUCTION.md").write_text(reproduction_md(summaries, figures))
