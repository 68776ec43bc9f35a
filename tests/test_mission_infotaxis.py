"""Infotaxis flown by the mission runner (the fake vehicle, lockstep): the navigator is the
infotaxis one, its belief is updated where the vehicle is, the source estimate is the
belief's maximum, and the entropy arrival rule declares arrival there."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from plume_pilot.cli import main
from plume_pilot.flight import fly_mission
from plume_pilot.infotaxis import InfotaxisNavigator
from plume_pilot.infotaxis_model import EncounterModel
from plume_pilot.mission import MissionRunner, mission_from_dict
from plume_pilot.mission.belief import check_belief_reach
from plume_pilot.navigation import NavigatorParams
from plume_pilot.vehicle.fake import FakeVehicle

ROOT = Path(__file__).resolve().parent.parent
SRC = (10.0, 0.0)  # (north, east); the wind blows south, so the plume trails south of it


class ModelPlume:
    """Odour hits drawn from infotaxis's own encounter model (a world its likelihood fits):
    in each 0.1 s block the sensor reads a puff with probability 1 - exp(-R(r | src) 0.1),
    seeded per block, so a flight is the same flight whoever reads it."""

    def __init__(self, src=SRC, seed=1, block_s=0.1):
        self.src, self.seed, self.block_s = src, seed, block_s
        self.model = EncounterModel()

    def __call__(self, t, ned):
        du, dw = -(ned[0] - self.src[0]), ned[1] - self.src[1]  # downwind is -north
        r = float(self.model.rate_hz(np.array(du), np.array(dw), 1.0))
        u = np.random.default_rng([self.seed, int(t / self.block_s)]).random()
        return 1.0 if u < -math.expm1(-r * self.block_s) else 0.0


def wind_south(t, ned):
    return (-1.0, 0.0)


def mission(max_entropy_bits=None, max_time_s=120.0):
    # A reading of 1.0 never reaches odour_level 2.0: the upwind-edge rule never declares
    # arrival, so what ends a flight is the entropy rule or the time limit.
    arrival = {"odour_level": 2.0}
    if max_entropy_bits is not None:
        arrival["max_entropy_bits"] = max_entropy_bits
    return mission_from_dict(
        {
            "sensor": {"threshold": 0.5},
            "strategy": {"navigator": {"strategy": "infotaxis", "ground_speed_m_s": 0.3}},
            "arrival": arrival,
            "max_mission_time_s": max_time_s,
        },
        "test",
    )


def belief_max_ne(nav: InfotaxisNavigator) -> tuple[float, float]:
    b = nav.belief(0)
    xy = nav.cell_positions_m(0)
    k = int(np.argmax(b))
    return float(xy[k, 0]), float(xy[k, 1])


def run(m, on_sample=None):
    v = FakeVehicle(ModelPlume(), wind_south, start_ned_m=(0.0, 0.0, 0.0))
    samples, events = [], []

    def sample(s):
        samples.append(s)
        if on_sample is not None:
            on_sample(r, s)

    r = MissionRunner(m, v, on_sample=sample, on_event=lambda t, text: events.append((t, text)))
    out = r.run()
    return out, r, samples, events


def test_infotaxis_flies_and_reports_the_beliefs_maximum(tmp_path):
    runners = []

    def make(*a, **kw):
        runners.append(MissionRunner(*a, **kw))
        return runners[-1]

    v = FakeVehicle(ModelPlume(), wind_south, start_ned_m=(0.0, 0.0, 0.0))
    res = fly_mission(mission(), v, tmp_path, quiet=True, runner=make)
    r = runners[0]
    assert isinstance(r.navigator, InfotaxisNavigator)
    assert res.outcome.outcome == "max_time"
    assert r.navigator.state.detections[0] >= 3
    est = json.loads((tmp_path / "summary.json").read_text())["source_estimate"]
    assert "infotaxis belief" in est["how"]
    n, e = belief_max_ne(r.navigator)
    assert (est["north_m"], est["east_m"]) == (n, e)
    assert est["ned_m"] == [n, e, -2.0]
    # The grid is in local NED: its cells lie upwind (north) and downwind of the first
    # detection, which was where the vehicle waited (the start).
    xy = r.navigator.cell_positions_m(0)
    assert math.isclose(xy[:, 0].max(), 22.0 - 0.25, abs_tol=0.1)
    assert math.isclose(xy[:, 0].min(), -2.0 + 0.25, abs_tol=0.1)
    assert est["uncertainty_m"] >= 0.25


def test_the_belief_is_updated_where_the_vehicle_is():
    out, r, samples, _ = run(mission())
    nav = r.navigator
    last = [s for s in samples if s.phase == "SEARCH"][-1]
    # The navigator's position is the vehicle's (telemetry), not its dead reckoning.
    assert np.allclose(nav.pos[0], (last.north_m, last.east_m), atol=1e-9)
    north = [s.north_m for s in samples if s.phase == "SEARCH"]
    assert max(north) > 1.0


def test_entropy_rule_declares_arrival_at_the_first_step_below_the_limit():
    limit = 6.0
    # Without the rule, the entropy the runner would have read at every step (reading the
    # belief does not change the flight: the same flight with and without the reads).
    seen = []
    _, _, s_read, _ = run(mission(), on_sample=lambda r, s: seen.append((s.t_s, r.navigator.entropy_bits(0))))
    _, _, s_quiet, _ = run(mission())
    assert [(s.t_s, s.north_m, s.east_m) for s in s_read] == [(s.t_s, s.north_m, s.east_m) for s in s_quiet]
    below = [t for t, h in seen if h is not None and h <= limit]
    assert below, "the belief never got this sharp: the test would prove nothing"
    # The uniform prior over 48 x 20 cells has log2(960) = 9.9 bits: the limit is not met at
    # the first detection.
    first = next(h for _, h in seen if h is not None)
    assert first > limit

    out, r, samples, events = run(mission(max_entropy_bits=limit))
    assert out.outcome == "arrived"
    assert "belief entropy" in out.reason
    h = float(re.search(r"belief entropy ([0-9.]+) bits", out.reason).group(1))
    assert h <= limit
    # Declared at the first step the entropy was at most the limit, not before or after.
    t_declared = next(t for t, text in events if text.startswith("arrival: flying to the source estimate"))
    assert math.isclose(t_declared, below[0], abs_tol=1e-9)
    est = r.arrival.declared
    assert r.source_estimate == est
    # Flown to the estimate (the belief's maximum when declared) and ended there.
    end = [s for s in samples if s.phase == "SEARCH"][-1]
    tol = r.mission.arrival.goto_tolerance_m + 0.1  # the last step's motion
    assert math.hypot(end.north_m - est.north_m, end.east_m - est.east_m) <= tol


def test_the_grid_must_hold_the_source_from_the_start():
    nav = NavigatorParams(strategy="infotaxis")
    assert check_belief_reach(nav, 20.0, 0.3) is None
    key, reason = check_belief_reach(nav, 30.0, 0.0)
    assert key == "strategy.navigator.infotaxis.grid_upwind_m" and "30.0 m downwind" in reason
    key, reason = check_belief_reach(nav, 10.0, -6.0)
    assert key == "strategy.navigator.infotaxis.grid_half_width_m" and "6.0 m crosswind" in reason
    assert check_belief_reach(NavigatorParams(), 300.0, 50.0) is None  # no belief, no grid


def test_demo_refuses_a_grid_that_cannot_hold_the_source(tmp_path, capsys):
    # The demo world's vehicle starts 15 m downwind of the source: a grid reaching 10 m
    # upwind of the first detection cannot hold it. Refused before the SITL starts.
    text = (
        (ROOT / "missions" / "infotaxis.yaml")
        .read_text()
        .replace("grid_upwind_m: 22.0", "grid_upwind_m: 10.0")
    )
    f = tmp_path / "short.yaml"
    f.write_text(text)
    rc = main(["demo", "--mission", str(f), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert str(f) in err and "strategy.navigator.infotaxis.grid_upwind_m" in err and "15.0 m downwind" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "sitl.log").exists()
