"""The MAVSDK backend in lockstep (``MavsdkVehicle(..., lockstep=True)``, ``fly --backend
mavsdk --lockstep``): the raw link's gate (plume_pilot/vehicle/mavsdk/raw_link.py) on a
loopback socket without a SITL, then whole flights against ``plume-pilot sitl --lockstep``
judged by its truth: the same seeded flight twice gives the same trajectory, and the demo
world is flown to arrival through the CLI. Waits are on vehicle time or conditions with
timeouts; the SITL's idle fallback is raised so a slow machine cannot change a flight."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from plume_common.mavlink_frames import parse_frames  # noqa: E402
from plume_pilot.flight import fly_mission  # noqa: E402
from plume_pilot.mission import load_mission  # noqa: E402
from plume_pilot.vehicle.mavlink.clock import ManualClock  # noqa: E402
from sim.sitl.process import SitlProcess, read_truth  # noqa: E402

pytest.importorskip("mavsdk")
from test_fly_mavsdk import write_files  # noqa: E402

from plume_pilot.vehicle.mavsdk import MavsdkVehicle  # noqa: E402
from plume_pilot.vehicle.mavsdk.raw_link import RawLink  # noqa: E402

# The SITL's client-traffic counters: libmavsdk's heartbeat (1 Hz of wall time) and its
# own requests at discovery leave on its wall clock, so their count is not the seed's.
_WALL_COUNTED = ("counters", "link")


class _Sdk:
    """What RawLink calls on libmavsdk."""

    def __init__(self) -> None:
        self.received: list[bytes] = []
        self.tx = None

    def subscribe_raw_bytes_to_be_sent(self, cb) -> None:
        self.tx = cb

    def pass_received_raw_bytes(self, data: bytes) -> None:
        self.received.append(data)


def _frame(mav, msg) -> bytes:
    buf = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return buf


def test_the_gate_holds_what_libmavsdk_would_answer_on_its_own_clock():
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    link = RawLink(f"udpout:127.0.0.1:{peer.getsockname()[1]}", ManualClock(), None, lockstep=True)
    sdk = _Sdk()
    try:
        link.open()
        link.set_source(1, 195)
        link.start(sdk)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=195)
        ts = _frame(mav, mav.timesync_encode(0, 0)) + _frame(mav, mav.timesync_encode(5, 7_000_000))
        enc = mav.set_position_target_local_ned_encode
        sp = lambda vx: _frame(mav, enc(9, 1, 1, 1, 3527, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0))  # noqa: E731
        # libmavsdk's TIMESYNC (its request and its answer) and an unasked setpoint never leave.
        sdk.tx(ts + sp(1.0))
        assert link.counters["tx_timesync_dropped"] == 2 and link.counters["tx_setpoint_resends_dropped"] == 1
        # The asked-for setpoint leaves once; a re-send of it, or of an older one, does not.
        link.expect_setpoint(2.0, 0.0, 0.0, 0.0)
        sdk.tx(sp(1.0) + sp(2.0) + sp(2.0))
        assert link.wait_setpoint_sent(0.0)
        (out,), _ = parse_frames(mavlink.MAVLink(None), peer.recv(1000))
        assert out.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and out.vx == 2.0
        assert link.counters["tx_setpoint_resends_dropped"] == 3
        # Our TIMESYNC answer leaves in libmavsdk's name, in sequence after its frames.
        link.send_timesync(11, 7_000_000)
        (ans,), _ = parse_frames(mavlink.MAVLink(None), peer.recv(1000))
        assert (ans.tc1, ans.ts1, ans.get_srcComponent()) == (11, 7_000_000, 195)
        assert ans.get_seq() == (out.get_seq() + 1) % 256
        # A request is awaited until its answer is released to libmavsdk, not before.
        sdk.tx(_frame(mav, mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
        peer.recv(1000)
        assert link.awaiting == {("COMMAND_LONG", 400): 1}
        ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        ack = ap.command_ack_encode(400, 0)
        link.release(_frame(ap, ack), ack)
        assert link.awaiting == {} and len(sdk.received) == 1
    finally:
        link.close()
        peer.close()


def _sitl(tmp: Path, sp: Path, autopilot: str, seed: int) -> SitlProcess:
    return SitlProcess(
        sp,
        url="udpin:127.0.0.1:0",
        port_file=tmp / "sitl.port",
        lockstep=True,
        idle_s=60.0,
        autopilot=autopilot,
        seed=seed,
        truth=tmp / "truth.jsonl",
        log=tmp / "sitl.log",
        duration_s=450.0,
    )


def _fly(tmp: Path, autopilot: str) -> dict:
    """The demo world from 8 m downwind (seed 3) flown through MAVSDK in lockstep by
    ``fly_mission``: the truth, the pilot's trajectory and summary, the gate's counters."""
    tmp.mkdir()
    sp, mp = write_files(tmp)
    with _sitl(tmp, sp, autopilot, seed=3) as proc:
        port = proc.wait_port(30)
        v = MavsdkVehicle(
            f"udpout:127.0.0.1:{port}", lockstep=True, log_path=tmp / "mavsdk.log", log_echo=None
        )
        fly_mission(load_mission(mp), v, tmp / "log", quiet=True)
        proc.stop()
    states, events, final = read_truth(tmp / "truth.jsonl")
    summary = json.loads((tmp / "log" / "summary.json").read_text())
    assert v.pump is not None and v.link is not None
    return {
        "states": states,
        "events": events,
        "final": final,
        "trajectory": (tmp / "log" / "trajectory.csv").read_bytes(),
        "summary": summary,
        "blind": v.pump.blind_releases,
        "late_setpoints": v.pump.setpoint_send_timeouts,
        "counters": dict(v.link.counters),
    }


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_same_seeded_lockstep_flight_through_mavsdk_twice_is_the_same_flight(tmp_path, autopilot):
    a, b = _fly(tmp_path / "a", autopilot), _fly(tmp_path / "b", autopilot)
    for r in (a, b):
        # Determinism holds while libmavsdk never had to be pumped blind, its sender thread
        # was never a second late with a setpoint, it retried no command on its wall-time
        # timeout, and the SITL never ran on by itself.
        assert r["blind"] == 0 and r["late_setpoints"] == 0 and r["counters"]["tx_request_retries"] == 0, r
        assert r["final"]["link"]["lockstep_idle"] == 0 and r["final"]["link"]["overruns"] == 0
        assert r["summary"]["outcome"] == "arrived" and r["final"]["success"]["0.5"]
        assert r["counters"]["tx_timesync_answers"] > 100  # ours, 10 Hz of vehicle time
        # Every setpoint the SITL took is one the pilot handed MAVSDK on vehicle time (any
        # re-send of MAVSDK's own, 20 Hz of wall time, was held back by the gate).
        c = r["final"]["counters"]  # ArduPilot counts those before GUIDED apart
        sent = r["summary"]["setpoint_stream"]["setpoints_sent"]
        assert c["rx_setpoint"] + c.get("rx_setpoint_not_guided", 0) == sent
        assert r["final"]["link"]["rx_sources"]["1:195"]["lost"] == 0  # re-sequenced
    # Every truth state and event is the same, and so is what the pilot logged.
    assert a["states"] == b["states"] and a["events"] == b["events"]
    assert a["trajectory"] == b["trajectory"]
    strip = lambda s: {k: v for k, v in s.items() if k != "wall_duration_s"}  # noqa: E731
    assert strip(a["summary"]) == strip(b["summary"])
    # The final record differs at most in the SITL's count of client traffic (see above).
    fa, fb = ({k: v for k, v in r["final"].items() if k not in _WALL_COUNTED} for r in (a, b))
    assert fa == fb


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_cli_flies_the_demo_world_to_arrival_through_mavsdk_in_lockstep(tmp_path, autopilot):
    sp, mp = write_files(tmp_path)
    with _sitl(tmp_path, sp, autopilot, seed=3) as proc:
        port = proc.wait_port(30)
        cmd = [sys.executable, "-m", "plume_pilot.cli", "fly", "--backend", "mavsdk", "--lockstep", "--quiet"]
        cmd += ["--connect", f"udpout:127.0.0.1:{port}", "--mission", str(mp), "--log", str(tmp_path / "log")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        proc.stop()
    states, events, final = read_truth(tmp_path / "truth.jsonl")
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert r.returncode == 0 and summary["outcome"] == "arrived", r.stderr[-2000:]
    assert final["success"]["0.5"] and final["landed"] and not final["failsafes"]
    assert final["link"]["lockstep_idle"] == 0
    assert set(final["link"]["rx_sources"]) == {"1:195"}  # flown by MAVSDK's identity
    stream = summary["setpoint_stream"]
    assert stream["setpoints_sent"] > 0 and stream["windows_below_10hz"] == 0, stream
