"""``plume-pilot fly`` on the command line: how a stop is named, bad connection strings,
MAVLink signing. The flights use the in-process fake vehicle or a pilot still connecting;
the in-flight SIGTERM runs the bundled SITL on a free loopback port."""

from __future__ import annotations

import errno
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from sitl_util import fly_cmd, free_udp_port_number, signal_once_offboard, start_fly

from plume_common import resources
from plume_common.signing import parse_signing_key
from plume_pilot.bundled_sitl import load_scenario, world_threshold
from plume_pilot.cli import main
from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO
from plume_pilot.flight import StopRequest, fly_mission
from plume_pilot.mission import load_mission
from plume_pilot.vehicle import ConnectTimeout
from plume_pilot.vehicle.fake import FakeVehicle
from sim.sitl.process import SitlProcess

# The example mission states every key, the sensor's threshold included.
EXAMPLE = load_mission(resources.mission_file("example.yaml"))


def _fake() -> FakeVehicle:
    return FakeVehicle(lambda t, ned: 0.0, lambda t, ned: (-1.0, 0.0))


@pytest.mark.parametrize("cause", ["SIGTERM", "Ctrl-C"])
def test_a_stop_is_reported_by_what_asked_for_it(tmp_path: Path, cause: str) -> None:
    stop = StopRequest()
    res = fly_mission(
        EXAMPLE, _fake(), tmp_path, quiet=True, stop_event=stop, on_connected=lambda: stop.set(cause)
    )
    assert res.outcome.exit_code == 130 and res.summary["outcome"] == "interrupted"
    if cause == "SIGTERM":
        assert "SIGTERM" in res.outcome.reason and "SIGTERM" in res.summary["reason"]
        assert "Ctrl-C" not in res.summary["reason"]
    else:  # as before: the runner's own words
        assert "(" not in res.summary["reason"]
    assert json.loads((tmp_path / "summary.json").read_text())["reason"] == res.summary["reason"]


def _wait_bound(port: int, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Until the pilot listens on ``port`` (its signal handlers are in place by then)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    return
                raise
        time.sleep(0.02)
    raise AssertionError(f"the pilot did not bind 127.0.0.1:{port}")


@pytest.mark.parametrize(
    "sig,text", [(signal.SIGTERM, "interrupted (SIGTERM)"), (signal.SIGINT, "interrupted")]
)
def test_signal_while_connecting_exits_130_naming_it(tmp_path: Path, sig: int, text: str) -> None:
    port = free_udp_port_number()
    p = subprocess.Popen(
        fly_cmd("--connect", f"udpin:127.0.0.1:{port}", "--timeout", "60", "--log", str(tmp_path / "log")),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_bound(port, p)
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1] == text
    assert "Traceback" not in err


def test_sigterm_in_flight_holds_and_names_sigterm(tmp_path: Path) -> None:
    scen = yaml.safe_load(DEMO_SCENARIO.read_text())
    scen["vehicle_start_ned_m"] = [0.2, 8.0, 0.0]
    sp = tmp_path / "scenario.yaml"
    sp.write_text(yaml.safe_dump(scen))
    # The demo mission leaves the threshold to the world (the demo fills it in); fly needs it stated.
    mission = yaml.safe_load(DEMO_MISSION.read_text())
    mission["sensor"] = {"threshold": world_threshold(load_scenario(sp))}
    mp = tmp_path / "mission.yaml"
    mp.write_text(yaml.safe_dump(mission))
    port = free_udp_port_number()
    fly_p = start_fly(
        "--connect", f"udpin://127.0.0.1:{port}", "--mission", str(mp), "--log", str(tmp_path / "log")
    )
    try:
        _wait_bound(port, fly_p)
        with SitlProcess(
            sp, port, speed=20.0, truth=tmp_path / "truth.jsonl", log=tmp_path / "sitl.log", duration_s=200.0
        ):
            out, status = signal_once_offboard(fly_p, signal.SIGTERM)
    finally:
        if fly_p.poll() is None:
            fly_p.kill()
            fly_p.wait()
    assert fly_p.returncode == 130, status
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and "SIGTERM" in summary["reason"]
    assert "Ctrl-C" not in summary["reason"] and "SIGTERM" in out
    # The status lines name it too: at once, and never as Ctrl-C.
    assert "plume-pilot fly: SIGTERM: holding the vehicle" in status and "Ctrl-C" not in status


def test_garbage_connection_string_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # plume_pilot.vehicle.mavlink.normalize_url refuses it (ValueError): exit 2, the message
    # naming what was given, before any socket is opened.
    assert main(["fly", "--connect", "garbage", "--timeout", "0.1", "--log", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "garbage" in err and "Traceback" not in err


class _Recorder:
    """Stands in for MavlinkVehicle: records how it was made, then cannot connect."""

    made: list[tuple[tuple, dict]] = []

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.made.append((args, kwargs))

    def connect(self, timeout_s: float) -> None:
        raise ConnectTimeout("no autopilot (test stand-in)")

    def close(self) -> None:
        pass


@pytest.mark.parametrize("key", ["correct horse battery staple", "ab" * 32])
def test_signing_key_reaches_the_vehicle(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, key: str) -> None:
    import plume_pilot.vehicle.mavlink as mavlink

    _Recorder.made = []
    monkeypatch.setattr(mavlink, "MavlinkVehicle", _Recorder)
    rc = main(
        ["fly", "--connect", "udpin:127.0.0.1:0", "--signing-key", key, "--log", str(tmp_path), "--quiet"]
    )
    assert rc == 3  # the stand-in's link failure
    ((args, kwargs),) = _Recorder.made
    assert kwargs["signing_key"] == parse_signing_key(key) and len(kwargs["signing_key"]) == 32
    assert args == ("udpin:127.0.0.1:0",) and kwargs["tlog"] == tmp_path / "flight.tlog"


def test_no_signing_key_no_signing(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import plume_pilot.vehicle.mavlink as mavlink

    _Recorder.made = []
    monkeypatch.setattr(mavlink, "MavlinkVehicle", _Recorder)
    assert main(["fly", "--connect", "udpin:127.0.0.1:0", "--log", str(tmp_path), "--quiet"]) == 3
    ((_, kwargs),) = _Recorder.made
    assert kwargs.get("signing_key") is None


@pytest.mark.parametrize("key", ["", "   "])
def test_empty_signing_key_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture, key: str) -> None:
    assert main(["fly", "--signing-key", key, "--log", str(tmp_path)]) == 2
    assert "--signing-key" in capsys.readouterr().err


def test_a_mission_the_runner_refuses_is_bad_input(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import plume_pilot.flight as flight
    from plume_common.dataconf import ConfigError

    def refuse(*_a: object, **_kw: object) -> None:
        raise ConfigError("not set", key="sensor.threshold")

    monkeypatch.setattr(flight, "fly_mission", refuse)
    assert main(["fly", "--connect", "udpin:127.0.0.1:0", "--log", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "sensor.threshold: not set" in err and "Traceback" not in err


def test_the_status_line_names_a_sigterm(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    stop = StopRequest()
    fly_mission(EXAMPLE, _fake(), tmp_path, stop_event=stop, on_connected=lambda: stop.set("SIGTERM"))
    cap = capsys.readouterr()
    (end,) = [ln for ln in (cap.out + cap.err).splitlines() if "END interrupted" in ln]
    assert "SIGTERM" in end and "Ctrl-C" not in end


# A flight up to its connect timeout, signed and with a mission loaded, in a fresh
# interpreter: what the fly command loads, function-level imports included.
_FLY_LOADS = """
import json, sys
from plume_pilot.cli import main
rc = main(["fly", "--connect", "udpin:127.0.0.1:0", "--timeout", "0.2", "--signing-key", "k",
           "--log", sys.argv[1], "--quiet"])
print(json.dumps({"rc": rc, "sim": sorted(m for m in sys.modules if m == "sim" or m.startswith("sim."))}))
"""


def test_a_flight_never_loads_the_simulator(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", _FLY_LOADS, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    rec = json.loads(out.stdout.splitlines()[-1])
    assert rec["rc"] == 3  # no heartbeat: it got as far as connecting
    assert rec["sim"] == []
