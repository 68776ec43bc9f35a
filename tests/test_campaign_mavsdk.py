"""A campaign whose full-loop flights the pilot flies through its MAVSDK backend
(``pilot_backend: mavsdk``): lockstep (``auto``) and free-running SITLs, the same records
and report as the pymavlink backend's, and the combinations it cannot fly refused before
anything starts."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from plume_pilot.campaign import load_campaign
from plume_pilot.campaign.flights import resolve_sitl_mode
from plume_pilot.campaign.spec import MAVSDK_MAX_SPEED, pilot_backend_refusal
from plume_pilot.cli import main

pytest.importorskip("mavsdk", reason="the MAVSDK backend's optional dependency (in the test extra)")

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "demo.yaml"
SCENARIO = ROOT / "missions" / "sitl" / "demo.yaml"


def write_campaign(tmp_path: Path, extra: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(
        f"name: test\nmission: {MISSION}\nscenario: {SCENARIO}\ngrid:\n  autopilot: [px4, ardupilot]\n"
        f"seed: 40\nmax_mission_time_s: 25\n{extra}"
    )
    return p


def test_auto_is_lockstep_for_both_backends():
    assert resolve_sitl_mode("auto") == "lockstep"
    assert resolve_sitl_mode("speed") == "speed"


def test_what_mavsdk_cannot_fly_is_named():
    assert pilot_backend_refusal("pymavlink", "lockstep", 100.0) is None
    assert pilot_backend_refusal("mavsdk", "speed", MAVSDK_MAX_SPEED) is None
    assert pilot_backend_refusal("mavsdk", "lockstep", 100.0) is None  # speed is not flown
    assert "at most" in pilot_backend_refusal("mavsdk", "speed", MAVSDK_MAX_SPEED + 1)


def test_the_backend_reaches_every_flight_and_keeps_old_hashes(tmp_path):
    mav = load_campaign(write_campaign(tmp_path, "pilot_backend: mavsdk\n"))
    assert {f.pilot_backend for f in mav.flights()} == {"mavsdk"}
    assert mav.config()["campaign"]["pilot_backend"] == "mavsdk"
    default = load_campaign(write_campaign(tmp_path, "", name="d.yaml"))
    assert {f.pilot_backend for f in default.flights()} == {"pymavlink"}
    # The default is left out of the recorded configuration, so campaigns flown before
    # the key existed still resume.
    assert "pilot_backend" not in default.config()["campaign"]
    over = load_campaign(write_campaign(tmp_path, "", name="o.yaml"), pilot_backend="mavsdk")
    assert over.spec.pilot_backend == "mavsdk"


@pytest.mark.parametrize(
    ("extra", "argv", "text"),
    [
        ("pilot_backend: grpc\n", [], "pilot_backend: must be one of"),
        ("pilot_backend: mavsdk\nsitl: {mode: speed, speed: 10}\n", [], "speed 10: at most"),
        (
            "sitl: {mode: speed, speed: 2}\n",
            ["--pilot-backend", "mavsdk", "--speed", "9"],
            "speed 9: at most",
        ),
    ],
)
def test_bad_backend_input_exits_2_before_anything_is_written(tmp_path, capsys, extra, argv, text):
    p = write_campaign(tmp_path, extra)
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and str(p) in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("mode", "flown", "said"),
    [("auto", "lockstep", "SITL lockstep, pilot mavsdk"), ("speed", "speed", "SITL speed x2, pilot mavsdk")],
)
def test_a_campaign_flown_through_mavsdk(tmp_path, capsys, mode, flown, said):
    p = write_campaign(tmp_path, f"pilot_backend: mavsdk\nsitl: {{mode: {mode}, speed: 2}}\n")
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), "--flights", "2", "--workers", "2"]) == 0
    err = capsys.readouterr().err
    assert said in err
    # libmavsdk's own lines are in each flight's logs, not on the campaign's console.
    assert "Discovered component" not in err and "system_impl" not in err
    for f in ("f0000", "f0001"):
        assert "Discovered component Autopilot" in (out / "flights" / f / "mavsdk.log").read_text()
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [r["autopilot"] for r in rows] == ["px4", "ardupilot"]
    for r in rows:
        assert r["sitl_mode"] == flown and r["error"] == ""
        assert float(r["sim_s"]) > 20.0  # it flew its 25 s
        assert float(r["setpoint_mean_hz"]) > 10.0 and r["setpoint_windows_below_10hz"] == "0"
        assert r["outcome"] == "max_time"  # 25 s is too short to reach the source from 15 m
    s = json.loads((out / "summary.json").read_text())
    assert s["pilot_backend"] == "mavsdk" and s["speed"] == (2.0 if flown == "speed" else None)
    assert "pilot backend mavsdk" in (out / "summary.md").read_text()


class _FakeSdk:
    """The two calls MavsdkLog makes of the mavsdk module."""

    def __init__(self) -> None:
        self.callback = None
        self.unsubscribed = 0

    def log_subscribe(self, cb):
        self.callback = cb

    def log_unsubscribe(self):
        self.unsubscribed += 1


def test_mavsdk_log_lines_go_to_the_file_and_only_warnings_to_the_console(tmp_path):
    import io
    from enum import IntEnum

    from plume_pilot.vehicle.mavsdk.log import MavsdkLog

    class Level(IntEnum):  # as mavsdk.LogLevel
        DEBUG = 0
        INFO = 1
        WARN = 2
        ERROR = 3

    sdk, echo = _FakeSdk(), io.StringIO()
    log = MavsdkLog(sdk, tmp_path / "mavsdk.log", echo=echo)
    log.close()  # never opened: nothing to undo
    assert sdk.unsubscribed == 0
    log.open()
    assert sdk.callback(Level.DEBUG, "Discovered component", "system_impl.cpp", 648) is True
    assert sdk.callback(Level.WARN, "heartbeats timed out", None, 0) is True
    log.close()
    assert sdk.unsubscribed == 1
    text = (tmp_path / "mavsdk.log").read_text()
    assert "DEBUG Discovered component (system_impl.cpp:648)" in text and "WARN heartbeats timed out" in text
    assert echo.getvalue() == "MAVSDK: warn: heartbeats timed out\n"
