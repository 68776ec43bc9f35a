"""The figures read without the code: the plume backdrop is the time-mean of the model (not
an aliased sampling of it), and each figure names what it draws. Checked on the matplotlib
objects (legends, labels, z-order, text extents), never on pixels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plume_common import dataconf
from plume_pilot import report
from plume_pilot.demo import DEMO_SCENARIO
from plume_pilot.report import figures
from plume_pilot.report.plume_mean import mean_concentration
from sim.config import WorldConfig
from sim.plume import PuffField, puff_sigmas, spread_coefficients
from sim.sitl.scenario import Scenario
from sim.wind import WindField


def _demo_world() -> WorldConfig:
    return dataconf.load(Scenario, DEMO_SCENARIO).world


def _without_meander(world: WorldConfig) -> WorldConfig:
    return dataclasses.replace(world, wind=dataclasses.replace(world.wind, meander_amplitude_m_s=0.0))


def _modulation(x_m: np.ndarray, c: np.ndarray, period_m: float) -> float:
    """Relative amplitude of the component of ``c`` periodic in ``period_m``: the Fourier
    amplitude at that wavelength of log c less a smooth (quartic in log x) trend, over a
    whole number of periods. A row of blobs one period apart scores far above 1."""
    r = np.log(np.maximum(c, 1e-300))
    lx = np.log(x_m)
    r = r - np.polyval(np.polyfit(lx, r, 4), lx)
    return float(2 * np.abs(np.mean(r * np.exp(-2j * np.pi * x_m / period_m))))


def _sampled_mean(world: WorldConfig, x_m: np.ndarray, every_s: float, n_fields: int = 1) -> np.ndarray:
    """The simulated plume's centreline concentration averaged over samples ``every_s``
    apart from 20 s to 60 s (the way the backdrop used to be made, at 1 s)."""
    dt = world.dt_s
    wind = WindField(world.wind, [np.random.default_rng(s) for s in range(n_fields)], 100.0)
    field = PuffField(world.plume, wind)
    pts = np.broadcast_to(np.stack([x_m, np.zeros_like(x_m)], axis=1)[None], (n_fields, x_m.size, 2))
    every = int(round(every_s / dt))
    acc, n = np.zeros(x_m.size), 0
    for k in range(int(round(60 / dt))):
        field.step(dt)
        if field.t_s > 20 and k % every == 0:
            acc += field.concentration(pts, world.plume.source_height_m).mean(axis=0)
            n += 1
    return acc / n


def test_backdrop_has_no_modulation_at_the_release_spacing() -> None:
    world = _demo_world()
    spacing = world.wind.mean_speed_m_s * world.plume.release_period_s
    x = np.arange(2.0, 14.0, 0.02)  # 12 periods
    c = mean_concentration(world, x, np.array([0.0]), world.plume.source_height_m)[0]
    assert _modulation(x, c, spacing) < 0.005
    # The measure does see aliasing: the plume sampled once per release period is blobs.
    locked = _sampled_mean(world, x, every_s=world.plume.release_period_s)
    assert _modulation(x, locked, spacing) > 1.0


def test_backdrop_carries_the_emission_downwind() -> None:
    """Mass flux: at the release height the crosswind integral of the mean is
    q / (U sqrt(2 pi) sigma_z(x / U)) wherever the puffs are small against x (meandering
    and wander only move mass crosswind)."""
    world = _demo_world()
    x = np.array([3.0, 8.0, 15.0])
    y = np.linspace(-4.0, 4.0, 801)
    c = mean_concentration(world, x, y, world.plume.source_height_m)
    u = world.wind.mean_speed_m_s
    a_h, a_z = spread_coefficients(world.plume, world.wind.turbulence_intensity, u)
    _, sz = puff_sigmas(world.plume, a_h, a_z, x / u)
    want = world.plume.emission_rate_per_s / (u * math.sqrt(2 * math.pi) * sz)
    np.testing.assert_allclose(np.trapezoid(c, y, axis=0), want, rtol=0.01)


@pytest.mark.parametrize(("meander", "n_fields", "rel"), [(False, 64, 0.05), (True, 256, 0.1)])
def test_backdrop_is_the_mean_of_the_simulated_plume(meander: bool, n_fields: int, rel: float) -> None:
    """Against the simulator itself, sampled at times not locked to the release period
    (every 0.35 s) over many worlds (independent wander; meander phases)."""
    world = _demo_world() if meander else _without_meander(_demo_world())
    x = np.array([3.0, 5.0, 8.0, 12.0])
    sim = _sampled_mean(world, x, every_s=0.35, n_fields=n_fields)
    c = mean_concentration(world, x, np.array([0.0]), world.plume.source_height_m)[0]
    np.testing.assert_allclose(c, sim, rtol=rel)


def test_flight_end_marker_is_drawn_above_the_source(tmp_path, monkeypatch) -> None:
    from matplotlib.figure import Figure

    from plume_pilot.demo import plot_flight

    saved: list[Figure] = []
    orig = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (saved.append(self), orig(self, *a, **k))[1])
    # A flight that ends on the source.
    plot_flight(tmp_path / "f.png", DEMO_SCENARIO, [{"plume_xy_m": [8.0, 0.5]}, {"plume_xy_m": [0.0, 0.0]}])
    (fig,) = saved
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert lines["end of flight"].get_zorder() > lines["source"].get_zorder()
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert {"start", "source", "end of flight"} <= set(labels)
    cbar = [a for a in fig.axes[0].child_axes if a.get_ylabel()]
    assert cbar and "C*" in cbar[0].get_ylabel()


# -- the paper's figures -------------------------------------------------------------------
def _summary(key: str, values: list[float], radii: tuple[float, ...], baseline: float | None) -> dict:
    groups = [
        {
            "group": i,
            "params": {key: v},
            "reference": False,
            "radius_m": r,
            "success_rate": 0.5 + 0.1 * r - 0.2 * v,
            "success_sd": 0.03,
            "baseline_success_rate": None if baseline is None else baseline * r,
        }
        for i, v in enumerate(values)
        for r in radii
    ]
    return {"groups": groups, "config": {"experiment": {"sweep": {key: values}, "radii_m": list(radii)}}}


@pytest.fixture
def saved(monkeypatch) -> list:
    """The figures the report saves, kept for inspection (and still written)."""
    out: list = []
    orig = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path, *a: (out.append(fig), orig(fig, path, *a))[1])
    return out


def test_success_figure_names_each_radius_baseline(tmp_path, saved) -> None:
    s = _summary(report.TI_KEY, [0.05, 0.15, 0.3], (0.15, 0.2, 0.25), baseline=1.0)
    report.fig_success(tmp_path, s, report.TI_KEY)
    (fig,) = saved
    ax = fig.axes[0]
    leg = ax.get_legend()
    texts = [t.get_text() for t in leg.get_texts()]
    for r in ("0.15", "0.2", "0.25"):
        assert f"R = {r} m" in texts
        entry = leg.legend_handles[texts.index(f"upwind baseline, R = {r} m")]
        # The entry shows the dotted line drawn for that radius, in its colour.
        (drawn,) = [ln for ln in ax.get_lines() if ln.get_label() == f"upwind baseline, R = {r} m"]
        assert entry.get_linestyle() == ":" and entry.get_color() == drawn.get_color()
        assert drawn.get_xdata().size == 3
    assert (
        len({h.get_color() for h, t in zip(leg.legend_handles, texts, strict=True) if "baseline" in t}) == 3
    )


def test_success_grid_names_each_line_baseline(tmp_path, saved) -> None:
    s = _summary("plume.release_period_s", [0.5, 1.0], (0.25,), baseline=1.0)
    for e in list(s["groups"]):
        e["params"][report.TI_KEY] = 0.15
        s["groups"].append({**e, "group": e["group"] + 10, "params": {**e["params"], report.TI_KEY: 0.3}})
    report.fig_success_grid(tmp_path, s, ["plume.release_period_s", report.TI_KEY], 0.25)
    texts = [t.get_text() for t in saved[0].axes[0].get_legend().get_texts()]
    for ti in ("0.15", "0.3"):
        assert f"turbulence_intensity = {ti}" in texts
        assert f"upwind baseline, turbulence_intensity = {ti}" in texts


def _paths(n_det: int, rng: np.random.Generator) -> list[dict]:
    t = np.linspace(0.0, 30.0, 301)
    x = 15.0 - 0.5 * t
    y = 0.05 * np.sin(t)
    # Onsets crowded near the source: too close for a number at each.
    dx = np.sort(rng.uniform(0.0, 3.0, n_det))[::-1]
    return [
        {
            "flier": f,
            "t_s": list(t),
            "x_m": list(x),
            "y_m": list(y + 0.1 * f),
            "success": f % 2 == 0,
            "detect_x_m": list(dx),
            "detect_y_m": list(rng.normal(0.0, 0.02, n_det)),
        }
        for f in range(4)
    ]


def test_paths_figure_explains_its_marks_and_numbers_never_overlap(tmp_path, saved) -> None:
    s = _summary(report.TI_KEY, [0.05, 0.15, 0.3], (0.25,), baseline=None)
    rng = np.random.default_rng(3)
    paths = {g: _paths(40, rng) for g in range(3)}
    report.fig_paths(tmp_path, s, paths, 0.25)
    (fig,) = saved
    legend = " | ".join(t.get_text() for t in fig.legends[0].get_texts())
    for what in ("succeeded", "failed", "start of a path", "R = 0.25 m around the source"):
        assert what in legend
    d = fig.axes[3]
    renderer = fig.canvas.get_renderer()
    numbers = [t for t in d.texts if t.get_text().isdigit()]
    boxes = [t.get_window_extent(renderer) for t in numbers]
    assert numbers and numbers[0].get_text() == "1"
    assert len(numbers) < 40  # the onsets are crowded: some keep only their colour
    for i, a in enumerate(boxes):
        assert not any(a.overlaps(b) for b in boxes[i + 1 :]), numbers[i].get_text()
    # Every onset is still identified by its colour, on a labelled scale.
    assert any("onset number" in a.get_ylabel() for a in fig.axes)


def test_lateral_deviation_inset_has_axis_labels(tmp_path, saved) -> None:
    s = _summary(report.TI_KEY, [0.05, 0.3], (0.25,), baseline=None)
    rng = np.random.default_rng(4)
    n = 200
    flights = {
        "group": np.repeat([0, 1], n),
        "started": np.ones(2 * n, bool),
        "success_r0.25m": np.ones(2 * n, bool),
        "lateral_deviation": rng.gamma(2.0, 0.1, 2 * n),
    }
    report.fig_lateral_pdf(tmp_path, s, flights, 0.25)
    (fig,) = saved
    (ins,) = fig.axes[0].child_axes
    assert ins.get_xlabel() == "TI" and "lateral deviation" in ins.get_ylabel()


def test_outcome_map_draws_end_points_above_the_source_over_the_mean_plume(tmp_path, monkeypatch) -> None:
    from matplotlib.figure import Figure

    from plume_common import resources
    from plume_pilot.campaign import load_campaign
    from plume_pilot.campaign.report import outcome_map

    saved: list[Figure] = []
    orig = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (saved.append(self), orig(self, *a, **k))[1])
    campaign = load_campaign(resources.mission_file("campaign", "demo.yaml"), flights=2)
    records = [
        {
            "full": {"end_plume_xy_m": [0.0, 0.0], "arrival": "correct"},
            "ideal": {"end_plume_xy_m": [1.0, -0.5]},
        },
        {
            "full": {"end_plume_xy_m": [4.0, 1.0], "arrival": "missed"},
            "ideal": {"end_plume_xy_m": [0.2, 0.1]},
        },
    ]
    outcome_map(tmp_path / "m.png", campaign, records)
    (fig,) = saved
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    star = lines.pop("source").get_zorder()
    assert {"full loop: correct (1)", "full loop: missed (1)", "ideal vehicle"} == set(lines)
    assert all(ln.get_zorder() > star for ln in lines.values())
    (mesh,) = ax.collections
    assert star > mesh.get_zorder()
    assert "C*" in ax.child_axes[0].get_ylabel()
