"""The pilot through MAVSDK (``MavsdkVehicle``, ``plume-pilot fly --backend mavsdk``) against
the bundled SITL, both flavours, judged by the SITL's ground truth.

Here the SITL runs free (``--speed``; lockstep through MAVSDK: tests/test_mavsdk_lockstep.py)
on a free loopback port and every wait is the pilot's own (vehicle time, conditions with
timeouts). The flights are the ones ``tests/test_fly_sitl.py`` flies with the
pymavlink backend: arrival, the wind-missing hold, a mode taken over (not fought)."""

from __future__ import annotations

import copy
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil
from sitl_util import assert_resumed_after_link_drop, ev

from plume_common import dataconf
from plume_pilot.demo import DEMO_MISSION, DEMO_SCENARIO
from plume_pilot.flight import fly_mission
from plume_pilot.mission import MissionRunner, load_mission
from plume_pilot.vehicle.mavlink import decode
from plume_pilot.vehicle.mavlink.clock import ManualClock, VehicleClock
from plume_pilot.vehicle.mavsdk import DirectMessage, MavsdkVehicle, mavsdk_url
from sim.plume import reference_threshold
from sim.sitl.process import SitlProcess, read_truth
from sim.sitl.scenario import Scenario

pytest.importorskip("mavsdk")
SPEED = 2.0  # free-running: a loaded machine stalls the pilot; PX4 holds after 1 s without a setpoint


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


SCENARIO = _merge(yaml.safe_load(DEMO_SCENARIO.read_text()), {"vehicle_start_ned_m": [0.2, 8.0, 0.0]})


def write_files(tmp: Path, scenario: dict | None = None, mission: dict | None = None) -> tuple[Path, Path]:
    sp, mp = tmp / "scenario.yaml", tmp / "mission.yaml"
    sp.write_text(yaml.safe_dump(_merge(SCENARIO, scenario or {})))
    threshold = reference_threshold(dataconf.load(Scenario, sp).world.plume)
    m = _merge(yaml.safe_load(DEMO_MISSION.read_text()), {"sensor": {"threshold": threshold}})
    mp.write_text(yaml.safe_dump(_merge(m, mission or {})))
    return sp, mp


def sitl(tmp: Path, sp: Path, autopilot: str, seed: int, duration_s: float) -> SitlProcess:
    """A free-running SITL listening on a free loopback port (the pilot udpouts to it)."""
    return SitlProcess(
        sp,
        url="udpin:127.0.0.1:0",
        port_file=tmp / "sitl.port",
        speed=SPEED,
        autopilot=autopilot,
        seed=seed,
        truth=tmp / "truth.jsonl",
        log=tmp / "sitl.log",
        duration_s=duration_s,
    )


def fly_through_mavsdk(tmp: Path, sp: Path, mp: Path, autopilot: str) -> tuple:
    """The mission ``mp`` flown by ``fly_mission`` through MAVSDK against a SITL of scenario
    ``sp``: the truth (states, events, final), the flight's summary and trajectory rows."""
    with sitl(tmp, sp, autopilot, seed=0, duration_s=200.0) as proc:
        port = proc.wait_port(30)
        vehicle = MavsdkVehicle(f"udpout:127.0.0.1:{port}")
        fly_mission(load_mission(mp), vehicle, tmp / "log", quiet=True)
        proc.stop()
    states, events, final = read_truth(tmp / "truth.jsonl")
    summary = json.loads((tmp / "log" / "summary.json").read_text())
    rows = list(csv.DictReader(open(tmp / "log" / "trajectory.csv")))
    return states, events, final, summary, rows


# ---------------------------------------------------------------------- pure parts
def test_connection_strings_in_mavsdk_form():
    assert mavsdk_url("udpout:127.0.0.1:14550") == "udpout://127.0.0.1:14550"
    assert mavsdk_url("udp://:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("tcp:10.0.0.2:5760") == "tcpout://10.0.0.2:5760"
    assert mavsdk_url("/dev/ttyUSB0:57600") == "serial:///dev/ttyUSB0:57600"
    with pytest.raises(ValueError, match="fixed port"):
        mavsdk_url("udpin:127.0.0.1:0")
    with pytest.raises(ValueError, match="not a connection string"):
        mavsdk_url("bogus")


def test_direct_messages_decode_as_pymavlink_ones():
    """MavlinkDirect's JSON goes through the pymavlink backend's decoder: ArduPilot's WIND
    (where it comes FROM) becomes the air velocity, GUIDED is OFFBOARD, stamps set the clock."""
    st, clock = decode.VehicleState(), VehicleClock(ManualClock())

    def take(typ: str, **fields) -> bool:
        return decode.apply(st, DirectMessage(typ, 1, 1, fields), 1000.0, clock, 1)

    assert take("HEARTBEAT", type=2, autopilot=3, base_mode=217, custom_mode=4, system_status=4)
    assert st.mode.value == "OFFBOARD" and st.mode_name == "GUIDED" and st.armed
    assert take("LOCAL_POSITION_NED", time_boot_ms=12050, x=1.0, y=2.0, z=-3.0, vx=0.1, vy=0.2, vz=0.0)
    assert clock.t_s == pytest.approx(12.05) and st.pos == (1.0, 2.0, -3.0)
    assert take("WIND", direction=270.0, speed=2.0, speed_z=0.0)  # from the west: blows east
    assert st.wind == pytest.approx((0.0, 2.0), abs=1e-9)
    assert take("NAMED_VALUE_FLOAT", time_boot_ms=12100, name="ODOR", value=3.5)
    assert st.odour == 3.5 and st.odour_t == pytest.approx(12.1)
    assert not decode.apply(st, DirectMessage("HEARTBEAT", 7, 1, {"autopilot": 8}), 1000.0, clock, 1)


def test_cli_refuses_what_mavsdk_cannot_do(tmp_path):
    _, mp = write_files(tmp_path)
    base = [sys.executable, "-m", "plume_pilot.cli", "fly", "--backend", "mavsdk", "--mission", str(mp)]
    for extra, said in (
        (["--connect", "udpin:127.0.0.1:0"], "fixed port"),
        (["--signing-key", "x" * 8, "--connect", "udpout:127.0.0.1:9"], "no --signing-key"),
    ):
        r = subprocess.run([*base, *extra, "--log", str(tmp_path / "log")], capture_output=True, text=True)
        assert r.returncode == 2 and "--backend mavsdk" in r.stderr and said in r.stderr, r.stderr
        assert "Traceback" not in r.stderr


def test_cli_without_mavsdk_says_how_to_install_it(tmp_path):
    _, mp = write_files(tmp_path)
    code = (
        "import sys; sys.modules['mavsdk'] = None\n"  # as if not installed: import fails
        "from plume_pilot.cli import main\n"
        f"sys.exit(main(['fly', '--backend', 'mavsdk', '--mission', {str(mp)!r}, "
        f"'--connect', 'udpout:127.0.0.1:9', '--log', {str(tmp_path / 'log')!r}]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "pip install 'plume-pilot[mavsdk]'" in r.stderr and "Traceback" not in r.stderr


# ---------------------------------------------------------------------- flights
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_cli_flies_to_the_source_through_mavsdk(tmp_path, autopilot):
    sp, mp = write_files(tmp_path)
    with sitl(tmp_path, sp, autopilot, seed=3, duration_s=450.0) as proc:
        port = proc.wait_port(30)
        cmd = [sys.executable, "-m", "plume_pilot.cli", "fly", "--backend", "mavsdk", "--quiet"]
        cmd += ["--connect", f"udpout:127.0.0.1:{port}", "--mission", str(mp), "--log", str(tmp_path / "log")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        proc.stop()
    states, events, final = read_truth(tmp_path / "truth.jsonl")
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert r.returncode == 0 and summary["outcome"] == "arrived", r.stderr[-2000:]
    assert final["success"]["2"] and final["landed"] and not final["failsafes"]
    assert summary["autopilot"] == autopilot
    stream = summary["setpoint_stream"]
    # The stream's rate is the pilot's threads' on this machine (a benchmark's figure, not a
    # test's): here only that it streamed and that the truth saw no setpoint-loss failsafe.
    assert stream["setpoints_sent"] > 0 and stream["stream_vehicle_s"] > 0, stream
    # Flown by MAVSDK: the commands the SITL counted came from MAVSDK's identity (1:195).
    assert set(final["link"]["rx_sources"]) == {"1:195"}
    # The flight's tlog (MAVSDK on raw://): both directions, as the pymavlink backend writes it.
    tlog = mavutil.mavlink_connection(str(tmp_path / "log" / "flight.tlog"), dialect="ardupilotmega")
    seen: dict[tuple[int, str], int] = {}
    while (m := tlog.recv_match()) is not None:
        key = (m.get_srcComponent(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
    # Every setpoint the pilot streamed, and MAVSDK's own wall-clock re-sends besides.
    assert seen[(195, "SET_POSITION_TARGET_LOCAL_NED")] >= stream["setpoints_sent"]
    assert seen[(1, "HEARTBEAT")] > 10 and seen[(1, "NAMED_VALUE_FLOAT")] > 100


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_wind_missing_holds_through_mavsdk(tmp_path, autopilot):
    sp, mp = write_files(
        tmp_path,
        scenario={"faults": {"wind_silent_after_s": 10.0}},
        mission={"max_mission_time_s": 30.0, "end_action": "rtl"},  # MAVSDK's return_to_launch
    )
    states, events, final, summary, rows = fly_through_mavsdk(tmp_path, sp, mp, autopilot)
    assert "wind_missing" in summary["failsafes"]
    held = [r for r in rows if 15.0 < float(r["t_s"]) < 29.0]
    assert held and all(r["phase"] == "WIND_HOLD" for r in held)
    still = [s for s in states if 17.0 < s["t_s"] < 29.0]
    assert still and max(math.hypot(*s["vel_ned_m_s"][:2]) for s in still) < 0.1
    assert summary["outcome"] == "max_time" and final["landed"] and not final["failsafes"]
    rtl = "AUTO.RTL" if autopilot == "px4" else "RTL"
    assert ev(events, "mode_change", to=rtl, cause="command") and summary["end_action"] == "rtl"


@pytest.mark.parametrize("autopilot,mode", [("px4", "POSCTL"), ("ardupilot", "LOITER")])
def test_mode_taken_over_is_not_fought_through_mavsdk(tmp_path, autopilot, mode):
    """After someone else's mode change the pilot stops, and so does MAVSDK's own re-send of
    the offboard setpoint: the SITL counts hardly more setpoints than the pilot sent, with the
    MAVSDK link kept open for 10 s of vehicle time after the flight ended (MAVSDK re-sending
    at its 20 Hz of wall time would add ~50 at this speed)."""
    sp, mp = write_files(tmp_path, scenario={"faults": {"mode_takeover": {"at_s": 14.0, "mode": mode}}})
    with sitl(tmp_path, sp, autopilot, seed=0, duration_s=200.0) as proc:
        port = proc.wait_port(30)
        vehicle = MavsdkVehicle(f"udpout:127.0.0.1:{port}")
        try:
            vehicle.connect(20.0)
            result = MissionRunner(load_mission(mp), vehicle, on_event=lambda t, s: None).run()
            t_end = vehicle.telemetry().t_s
            tel = vehicle.wait_until(t_end + 10.0, timeout_s=5.0)
            sent = vehicle.stream_stats()["setpoints_sent"]
            proc.stop()  # while MAVSDK is still connected: its counters are final
        finally:
            vehicle.close()
    states, events, final = read_truth(tmp_path / "truth.jsonl")
    assert result.outcome.value == "mode_changed" and result.exit_code == 1
    assert tel.t_s >= t_end + 10.0 - 0.1
    t_take = ev(events, "mode_takeover")[0]["t_s"]
    assert not [e for e in ev(events, "mode_change", cause="command") if e["t_s"] > t_take]
    assert max(s for s in vehicle.sessions[-1]) <= t_take + 0.5
    # Every setpoint MAVSDK sends on its own comes on top of the pilot's (a few while the
    # pilot's thread stalled > 50 ms of wall time in flight, MAVSDK's re-send interval).
    extra = final["counters"]["rx_setpoint"] - sent
    assert 0 <= extra <= 10 + 0.02 * sent, (final["counters"], sent)
    assert final["armed"] and not final["landed"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_link_drop_and_restore_through_mavsdk(tmp_path, autopilot):
    """The link goes silent for 5 s: the pilot stops commanding, the autopilot's own failsafe
    acts (PX4 Hold after COM_OF_LOSS_T, ArduPilot's GUIDED timeout), and once the heartbeat is
    back the pilot takes offboard control again through a fresh Offboard plugin."""
    sp, mp = write_files(
        tmp_path,
        scenario={"faults": {"link_drop": {"start_s": 12.0, "duration_s": 5.0}}},
        mission={"max_mission_time_s": 35.0, "failsafes": {"link_timeout_s": 1.5}},
    )
    states, events, final, summary, rows = fly_through_mavsdk(tmp_path, sp, mp, autopilot)
    assert "link_lost" in summary["failsafes"]
    assert_resumed_after_link_drop(events, rows, autopilot)
    assert summary["outcome"] in ("max_time", "arrived", "plume_lost") and final["landed"]
