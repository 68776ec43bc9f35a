"""docs/mavsdk_examples.py's flavour option: the files each flavour writes, and what is not
run against ArduPilot (nothing here starts a SITL or an example)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from script_util import load_script


def _script():
    return load_script("docs/mavsdk_examples.py", "mavsdk_examples_script")


def _examples(tmp_path: Path, *names: str) -> Path:
    root = tmp_path / "examples"
    root.mkdir()
    for name in names:
        (root / name).write_text('drone.connect(system_address="udpin://0.0.0.0:14540")\n')
    return root


def test_ardupilot_not_applicable_and_hardware_are_recorded_without_running(tmp_path):
    mod = _script()
    root = _examples(tmp_path, "do_orbit.py", "gimbal.py")
    results, table = tmp_path / "r.json", tmp_path / "t.md"
    argv = [str(root), "--python", sys.executable, "--autopilot", "ardupilot"]
    assert mod.main([*argv, "--results", str(results), "--table", str(table)]) == 0
    rows = json.loads(results.read_text())["results"]
    assert rows["do_orbit.py"]["verdict"] == "not-applicable"
    assert "handle_command_int_packet" in rows["do_orbit.py"]["reason"]
    assert rows["gimbal.py"]["verdict"] == "hardware"
    text = table.read_text()
    assert text.startswith("# MAVSDK-Python's examples against `plume-pilot sitl --autopilot ardupilot`")
    assert "**2 examples: 0 pass, 0 fail, 1 hardware, 1 not-applicable, 0 api-mismatch.**" in text
    assert "LOIT_SPEED" in text


def test_px4_runs_what_ardupilot_does_not_and_keeps_its_own_files():
    mod = _script()
    assert mod.NOT_ON["px4"] == {}
    assert set(mod.NOT_ON["ardupilot"]).isdisjoint(mod.HARDWARE)
    assert "MPC_XY_VEL_MAX" in mod.PARAM_FILE["px4"] and "LOIT_SPEED" in mod.PARAM_FILE["ardupilot"]
    # Every not-applicable verdict names its source (a file, a function or a pull request).
    for reason in mod.NOT_ON["ardupilot"].values():
        assert ".cpp" in reason or ".h" in reason or "pull request" in reason


def test_default_paths_per_flavour(tmp_path, monkeypatch):
    mod = _script()
    seen = {}

    def fake_run_one(script, root, python, timeout_s, sitl, logs, autopilot):
        seen["autopilot"] = autopilot
        return {"example": script.name, "verdict": "hardware", "reason": "x"}

    monkeypatch.setattr(mod, "run_one", fake_run_one)
    monkeypatch.setattr(mod, "DOCS", tmp_path)
    root = _examples(tmp_path, "takeoff_and_land.py")
    assert mod.main([str(root), "--python", sys.executable, "--autopilot", "ardupilot"]) == 0
    assert seen["autopilot"] == "ardupilot"
    assert (tmp_path / "mavsdk_examples_ardupilot.json").exists()
    assert not (tmp_path / "mavsdk_examples.json").exists()
    assert mod.main([str(root), "--python", sys.executable]) == 0
    assert seen["autopilot"] == "px4" and (tmp_path / "mavsdk_examples.json").exists()
