"""``plume-pilot demo``: the one-command flight against the bundled SITL, judged by the
simulator's truth, with logs and a PNG."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from plume_common import dataconf
from plume_pilot.cli import build_parser, main
from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO
from plume_pilot.metrics import judge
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
