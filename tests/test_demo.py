"""``plume-pilot demo``: the one-command flight against the bundled SITL, judged by the
simulator's truth, with logs and a PNG."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
import yaml

from plume_common import dataconf
from plume_pilot.cli import build_parser, main
from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO, run_demo
from plume_pilot.metrics import judge, source_estimate_error_m
from plume_pilot.mission import load_mission
from plume_pilot.testing import fly_against_sitl
from sim.sitl.scenario import Scenario


def test_demo_defaults_need_no_arguments():
    args = build_parser().parse_args(["demo"])
    assert args.mission == str(DEMO_MISSION) and args.scenario == str(DEMO_SCENARIO)
    load_mission(DEMO_MISSION)
    dataconf.load(Scenario, DEMO_SCENARIO)


@pytest.mark.parametrize("speed", [None, "10"], ids=["lockstep", "speed10"])
def test_demo_flies_and_reports(tmp_path, capsys, speed):
    # The demo's world with the vehicle starting 8 m downwind, so the test flight is short.
    # Lockstep is the default; --speed keeps the real-time-like run.
    scen = yaml.safe_load(DEMO_SCENARIO.read_text())
    scen["vehicle_start_ned_m"] = [0.2, 8.0, 0.0]
    sp = tmp_path / "scenario.yaml"
    sp.write_text(yaml.safe_dump(scen))
    out = tmp_path / "out"
    args = ["demo", "--out", str(out), "--scenario", str(sp), "--seed", "3", "--quiet"]
    rc = main(args + (["--speed", speed] if speed else []))
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "result (ground truth): SUCCESS" in text and str(out) in text
    for name in (
        "flight.tlog",
        "trajectory.csv",
        "summary.json",
        "truth.jsonl",
        "verdict.json",
        "flight.png",
    ):
        assert (out / name).stat().st_size > 0, name
    assert (out / "flight.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    v = json.loads((out / "verdict.json").read_text())
    assert v["success"] and v["closest_approach_m"] <= v["success_radius_m"]
    # The pilot's estimate of the source (strongest odour) beats where it started from.
    assert v["source_estimate_error_m"] < 8.0
    idle = json.loads((out / "truth.jsonl").read_text().splitlines()[-1])["link"]["lockstep_idle"]
    assert idle == 0


def test_the_pilot_flies_the_same_search_in_either_local_frame(tmp_path):
    # The pilot works in whatever local NED the autopilot gives it: with the origin at the
    # start (home, the default) and below the source (the old frame) the lockstep flight is
    # the same in the truth, to the rounding of float32 positions on the wire, and its
    # estimate differs by exactly the start's position, which the error takes out.
    runs = {}
    for origin in ("home", "source"):
        scen = yaml.safe_load(DEMO_SCENARIO.read_text())
        scen["vehicle_start_ned_m"] = [0.2, 8.0, 0.0]
        scen["local_origin"] = origin
        sp = tmp_path / f"{origin}.yaml"
        sp.write_text(yaml.safe_dump(scen))
        r = run_demo(DEMO_MISSION, sp, out_dir=tmp_path / origin, seed=3, plot=False, quiet=True)
        states = [json.loads(ln) for ln in (tmp_path / origin / "truth.jsonl").read_text().splitlines()]
        runs[origin] = (r, [s["plume_xy_m"] for s in states if s["type"] == "state"])
    (home, home_xy), (old, old_xy) = runs["home"], runs["source"]
    assert (
        home["success"]
        and old["success"]
        and home["pilot"]["outcome"] == old["pilot"]["outcome"] == "arrived"
    )
    assert len(home_xy) == len(old_xy)
    assert max(math.dist(a, b) for a, b in zip(home_xy, old_xy, strict=True)) < 0.01
    eh, eo = home["pilot"]["source_estimate"]["ned_m"], old["pilot"]["source_estimate"]["ned_m"]
    assert (eo[0] - eh[0], eo[1] - eh[1]) == pytest.approx((0.2, 8.0), abs=1e-3)
    err_h, err_o = home["verdict"]["source_estimate_error_m"], old["verdict"]["source_estimate_error_m"]
    assert err_h == pytest.approx(err_o, abs=1e-3) and err_h < 2.0


def test_source_estimate_error_takes_the_local_origin_out():
    sc = Scenario(source_ned_m=[1.0, -2.0], vehicle_start_ned_m=[4.0, 2.0, 0.0])
    # Local (-3, -4) is the source (the start is at (4, 2) of the scenario, the source at (1, -2)).
    assert source_estimate_error_m((-3.0, -4.0), sc) == pytest.approx(0.0)
    assert source_estimate_error_m((0.0, 0.0), sc) == pytest.approx(5.0)  # the start itself
    old = Scenario(source_ned_m=[1.0, -2.0], vehicle_start_ned_m=[4.0, 2.0, 0.0], local_origin="source")
    assert source_estimate_error_m((3.0, 4.0), old) == pytest.approx(5.0)  # local = from the source


@pytest.mark.sitl(scenario=str(DEMO_SCENARIO), seed=3)
def test_demo_mission_reaches_the_source_by_the_truth(sitl):
    # The end-to-end flight through the plugin: the demo's mission in the demo's world (the
    # whole approach, from the scenario's start), judged by the SITL's truth as the demo is.
    report = fly_against_sitl(DEMO_MISSION, sitl)
    v = judge(report.summary, report.truth_states, report.final)
    assert v["success"] and v["pilot_claim_correct"], (report.result.reason, v)
    assert report.outcome == "arrived" and v["autopilot_failsafes"] == []
    assert report.final["link"]["lockstep_idle"] == 0


def test_unusable_out_dir_is_bad_input(tmp_path, capsys):
    f = tmp_path / "a-file"
    f.write_text("")
    assert main(["demo", "--out", str(f / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(f / "out") in err and "Traceback" not in err


def test_plot_flight_draws_without_pyplot(tmp_path):
    # The library draws on a bare Figure: no pyplot state, no backend switch in the caller.
    code = (
        "import sys, matplotlib\n"
        "from pathlib import Path\n"
        "from plume_pilot.demo import DEMO_SCENARIO, plot_flight\n"
        # the raw setting: get_backend() would resolve it, importing pyplot
        "backend = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        f"plot_flight(Path({str(tmp_path / 'f.png')!r}), DEMO_SCENARIO,\n"
        "            [{'plume_xy_m': [8.0, 0.5]}, {'plume_xy_m': [1.0, 0.1]}])\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "assert dict.__getitem__(matplotlib.rcParams, 'backend') == backend\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
