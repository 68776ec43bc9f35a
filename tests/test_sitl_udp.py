"""The SITL as a process on loopback UDP, flown by a pymavlink client: both flavours, the
timing rules at --speed 1 and at a high speed factor, lockstep, truth file, exits, bad input.
Waits are on conditions (vehicle time, messages) with timeouts, never fixed sleeps."""

from __future__ import annotations

import math
import signal
import subprocess

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import REPO, UdpClient, bad_scenario_stderr, px4_mode, read_truth, sitl_cmd, write_scenario

ACC = mavlink.MAV_RESULT_ACCEPTED
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
STEP_S = 0.01
HOME_ALT_M = 488.0


@pytest.fixture
def client():
    clients = []

    def make(**kw) -> UdpClient:
        c = UdpClient(**kw)
        clients.append(c)
        return c

    yield make
    for c in clients:
        c.close()


def _ready(c: UdpClient) -> bool:
    ss = c.last.get("SYS_STATUS")
    return bool(ss and ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)


def _fly_px4(c: UdpClient) -> dict:
    c.connect()
    hb = c.last["HEARTBEAT"]
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    c.wait(lambda: _ready(c), 20, "pre-arm checks")
    assert c.command(ARM, 1) == ACC
    assert (
        c.command(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan, HOME_ALT_M + 2.0)
        == ACC
    )
    c.wait(lambda: c.heartbeat_mode() == px4_mode(4, 3) and -c.position().z > 1.9, 30, "takeoff -> hold")
    c.stream = (0.0, -1.0, 0.0)  # 1 m/s west (upwind)
    c.wait_vehicle_s(c.vehicle_ms / 1000 + 0.5)
    assert c.command(SET_MODE, 1, 6) == ACC
    c.wait(lambda: c.heartbeat_mode() == px4_mode(6), 10, "OFFBOARD in heartbeat")
    p0 = c.position()
    c.wait_vehicle_s(p0.time_boot_ms / 1000 + 5.0)
    p1 = c.position()
    return {"p0": p0, "p1": p1}


def test_pymavlink_flies_px4_offboard_reads_position_wind_odour_and_lands(client, tmp_path):
    truth = tmp_path / "truth.jsonl"
    c = client()
    c.start("--speed", "5", "--seed", "4", "--truth", str(truth), tmp_path=tmp_path)
    f = _fly_px4(c)
    p0, p1 = f["p0"], f["p1"]
    dt = (p1.time_boot_ms - p0.time_boot_ms) / 1000
    assert p1.vy == pytest.approx(-1.0, abs=0.01) and abs(p1.vx) < 0.01
    assert (p1.y - p0.y) / dt == pytest.approx(-1.0, abs=0.05)
    assert -p1.z == pytest.approx(2.0, abs=0.1)
    w = c.last["WIND_COV"]
    assert w.wind_y == pytest.approx(1.0, abs=0.4) and abs(w.wind_x) < 0.4  # wind from the west
    g = c.last["GLOBAL_POSITION_INT"]
    assert g.relative_alt == pytest.approx(2000, abs=100)
    odour = c.last["NAMED_VALUE_FLOAT"]
    assert odour.name == "ODOR" and odour.value >= 0.0
    c.stream = None
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACC
    c.wait(lambda: not c.armed(), 60, "land + auto-disarm")
    assert c.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    c.proc.send_signal(signal.SIGTERM)
    assert c.proc.wait(timeout=20) == 0
    recs = read_truth(truth)
    final = recs[-1]
    assert final["type"] == "final" and final["armed"] is False and final["landed"] is True
    assert final["failsafes"] == []  # landing on command: no failsafe
    states = [r for r in recs if r["type"] == "state"]
    moved = [s for s in states if s["mode"] == "OFFBOARD"]
    assert moved and moved[-1]["ned_m"][1] < moved[0]["ned_m"][1] - 3.0
    assert final["link"]["rx_frames"] > 100 and final["link"]["rx_bad_frames"] == 0


def test_pymavlink_flies_ardupilot_guided(client, tmp_path):
    c = client()
    c.start("--speed", "5", "--autopilot", "ardupilot", tmp_path=tmp_path)
    c.connect()
    assert c.last["HEARTBEAT"].autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    c.wait(lambda: _ready(c), 20, "pre-arm checks")
    assert c.command(SET_MODE, 1, 4) == ACC
    c.wait(lambda: c.heartbeat_mode() == 4, 10, "GUIDED in heartbeat")
    assert c.command(ARM, 1) == ACC
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.5) == ACC
    c.wait(lambda: -c.position().z > 2.4, 30, "takeoff")
    c.stream = (0.5, 0.0, 0.0)
    t0 = c.vehicle_ms / 1000
    c.wait_vehicle_s(t0 + 5.0)
    p = c.position()
    assert p.vx == pytest.approx(0.5, abs=0.01)
    w = c.last["WIND"]
    assert w.speed == pytest.approx(1.0, abs=0.4)
    assert abs((w.direction - 270.0 + 180) % 360 - 180) < 25  # comes FROM the west
    c.stream = None
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACC
    c.wait(lambda: c.heartbeat_mode() == 9, 10, "LAND")
    c.wait(lambda: not c.armed(), 60, "landed and disarmed")


def _param_set(c: UdpClient, name: str, value: float) -> None:
    c.send(c.packer.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
    c.wait(
        lambda: (
            (pv := c.last.get("PARAM_VALUE")) is not None
            and pv.param_id == name
            and abs(pv.param_value - value) < 1e-6
        ),
        10,
        f"PARAM_VALUE {name}",
    )


@pytest.mark.parametrize("speed", ["1", "50"])
def test_offboard_loss_fires_at_com_of_loss_t_in_sim_time_over_udp(client, tmp_path, speed):
    truth = tmp_path / "truth.jsonl"
    c = client()
    c.start("--speed", speed, "--truth", str(truth), tmp_path=tmp_path)
    c.connect()
    _param_set(c, "COM_OF_LOSS_T", 0.5)
    c.wait(lambda: _ready(c), 20, "pre-arm")
    assert c.command(ARM, 1) == ACC
    c.stream = (0.0, 0.0, -0.5)
    c.wait_vehicle_s(c.vehicle_ms / 1000 + 0.5)
    assert c.command(SET_MODE, 1, 6) == ACC
    c.wait_vehicle_s(c.vehicle_ms / 1000 + 1.0)
    c.stream = None
    last_sent_ms = c.sent_setpoints[-1]
    c.wait(lambda: c.heartbeat_mode() == px4_mode(4, 3), 20, "Hold after offboard loss")
    texts = [m.text for _, m in c.log if m.get_type() == "STATUSTEXT"]
    assert any("offboard lost" in t.lower() for t in texts)
    c.proc.send_signal(signal.SIGINT)
    assert c.proc.wait(timeout=20) == 0
    recs = read_truth(truth)
    (ev,) = [r for r in recs if r.get("event") == "offboard_loss_failsafe"]
    # In sim time: lost at the first step at which the newest setpoint is COM_OF_LOSS_T old
    # (offboardCheck.cpp).
    assert 0.5 - 1e-6 <= ev["t_s"] - ev["last_setpoint_t_s"] < 0.5 + STEP_S
    # The last setpoint the client sent (stamped with the vehicle time it had seen) arrived
    # after it was sent; at 1x within a few steps (at 50x the loopback latency is scaled by 50
    # and depends on the machine's load, so it is not bounded here).
    lag_s = ev["last_setpoint_t_s"] - last_sent_ms / 1000
    assert lag_s >= -1e-6 and (speed != "1" or lag_s < 0.2)
    assert recs[-1]["failsafes"] == ["offboard_loss_failsafe"]


@pytest.mark.parametrize("speed", ["1", "50"])
def test_guided_timeout_fires_at_guid_timeout_in_sim_time_over_udp(client, tmp_path, speed):
    truth = tmp_path / "truth.jsonl"
    c = client()
    c.start("--speed", speed, "--autopilot", "ardupilot", "--truth", str(truth), tmp_path=tmp_path)
    c.connect()
    _param_set(c, "GUID_TIMEOUT", 1.0)
    c.wait(lambda: _ready(c), 20, "pre-arm")
    assert c.command(SET_MODE, 1, 4) == ACC
    assert c.command(ARM, 1) == ACC
    c.stream = (1.0, 0.0, -0.5)  # climb out and fly north
    c.wait(lambda: -c.position().z > 1.0, 20, "climbing on velocity targets")
    c.stream = None
    t_stop = c.vehicle_ms / 1000
    c.wait(lambda: c.position().time_boot_ms > (t_stop + 3.0) * 1000, 20, "3 s after the stream stopped")
    p = c.position()
    assert math.sqrt(p.vx**2 + p.vy**2 + p.vz**2) < 0.01 and c.heartbeat_mode() == 4  # stopped, GUIDED
    assert -p.z > 1.0  # holding in the air
    c.proc.terminate()
    assert c.proc.wait(timeout=20) == 0
    events = [r for r in read_truth(truth) if r.get("event") == "guided_timeout"]
    # At 50x a client descheduled for 20 ms of wall misses 1 s of vehicle time, and the
    # timeout rightly fires mid-stream too: each one fires at GUID_TIMEOUT, the last one
    # is the stop's.
    assert events and events[-1]["t_s"] > t_stop
    for e in events:
        assert 1.0 < e["t_s"] - e["last_setpoint_t_s"] <= 1.0 + STEP_S + 1e-6
    ev = events[-1]
    lag_s = ev["last_setpoint_t_s"] - c.sent_setpoints[-1] / 1000
    assert lag_s >= -1e-6 and (speed != "1" or lag_s < 0.2)


def _lockstep_flight(client, tmp_path, tag: str) -> list[dict]:
    truth = tmp_path / f"truth_{tag}.jsonl"
    c = client()
    # A 60 s idle timeout: a slow or loaded machine cannot make the SITL run on without the
    # client, so lockstep_idle == 0 and the bit-for-bit comparison test the lockstep rule only.
    c.start(
        "--lockstep",
        "--lockstep-idle-s",
        "60",
        "--seed",
        "9",
        "--duration",
        "14",
        "--truth",
        str(truth),
        tmp_path=tmp_path,
    )
    # Stream from the first message on: a client that echoes only after connect() returns
    # may have drained everything the SITL sends up to its first lead (0.1 s) without echoing,
    # and both would wait (until the idle timeout) - a race with the machine's speed.
    c.stream = (0.0, 0.0, 0.0)
    state = {"armed_sent": False, "offb_sent": False}

    def on_setpoint(t: int) -> None:
        # Deterministic in vehicle time: commands right after a setpoint, at fixed vehicle times.
        if t >= 2000 and not state["armed_sent"]:
            state["armed_sent"] = True
            c.send(c.packer.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        if t >= 2500 and not state["offb_sent"]:
            state["offb_sent"] = True
            c.send(c.packer.mav.command_long_encode(1, 1, SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        c.stream = (0.3 * math.sin(t / 1000.0), -0.5, -0.3 if t < 8000 else 0.0)

    c.on_setpoint = on_setpoint
    c.connect()

    def script() -> bool:
        return c.proc.poll() is not None

    c.wait(script, 120, "lockstep run to --duration")
    assert c.proc.wait(timeout=20) == 0
    # Never more than the lead (100 ms) ahead of the newest echo the client had sent.
    sent = 0
    for vt, _m in c.log:
        while sent < len(c.sent_setpoints) - 1 and c.sent_setpoints[sent + 1] < vt:
            sent += 1
        if c.sent_setpoints and vt > c.sent_setpoints[0]:
            assert vt <= c.sent_setpoints[sent] + 100 + 10, (vt, c.sent_setpoints[sent])
    return read_truth(truth)


def test_lockstep_bounded_lead_and_deterministic(client, tmp_path):
    a = _lockstep_flight(client, tmp_path, "a")
    b = _lockstep_flight(client, tmp_path, "b")
    assert a[-1]["type"] == "final" and a[-1]["t_s"] == pytest.approx(14.0)
    assert any(r.get("event") == "mode_change" and r["to"] == "OFFBOARD" for r in a)
    sa = [r for r in a if r["type"] == "state"]
    sb = [r for r in b if r["type"] == "state"]
    assert sa[-1]["in_air"] and sa[-1]["mode"] == "OFFBOARD"
    assert a[-1]["link"]["lockstep_idle"] == 0
    assert sa == sb  # same seed, same client script: the same flight, bit for bit


def test_duration_exits_zero_with_final_record(tmp_path):
    truth = tmp_path / "t.jsonl"
    p = subprocess.run(
        sitl_cmd("--speed", "20", "--duration", "3", "--truth", str(truth), "--mavlink", "udpin:127.0.0.1:0"),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    recs = read_truth(truth)
    assert recs[0]["event"] == "boot" and recs[-1]["type"] == "final"
    assert recs[-1]["t_s"] == pytest.approx(3.0)


@pytest.mark.parametrize(
    "yaml_text,needle",
    [
        ("world:\n  wind:\n    mean_speed_m_s: -1\n", "world.wind.mean_speed_m_s"),
        ("vehicle:\n  max_sped_m_s: 3\n", "vehicle.max_sped_m_s"),
        ("faults:\n  link_drop: {start_s: 1}\n", "faults.link_drop"),
        ("source_ned_m: [0, 0, -5]\n", "source_ned_m"),
        ("local_origin: gps\n", "local_origin"),
        ("- just\n- a list\n", "mapping"),
    ],
)
def test_bad_scenario_exits_2_naming_file_and_key(tmp_path, yaml_text, needle):
    path = write_scenario(tmp_path, yaml_text)
    assert needle in bad_scenario_stderr(path)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--mavlink", "tcp:127.0.0.1:5760"], "udpout"),
        (["--mavlink", "udpout:127.0.0.1:notaport"], "port"),
        (["--speed", "0"], "--speed"),
        (["--scenario", "/nonexistent/x.yaml"], "/nonexistent/x.yaml"),
        (["--truth", "/nonexistent/dir/t.jsonl"], "--truth"),
        (["--seed", "-5"], "--seed"),
        (["--mavlink", "udpin:192.0.2.1:14550"], "udpin:192.0.2.1:14550"),  # not this host's address
    ],
)
def test_bad_arguments_exit_2_without_traceback(args, needle):
    p = subprocess.run(
        sitl_cmd(*args, "--duration", "1"), cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr


def test_bundled_scenarios_load():
    from plume_pilot.bundled_sitl import load_scenario

    for name in ("default.yaml", "demo.yaml"):
        sc = load_scenario(REPO / "missions" / "sitl" / name)
        # The source is at the flying altitude: a low flight can smell it.
        assert sc.world.plume.source_height_m == pytest.approx(sc.vehicle.takeoff_alt_m)


def test_second_endpoint_udpin_serves_a_ground_station(client, tmp_path):
    """--mavlink twice: the pilot's udpout link and a udpin port a ground station talks to."""
    from sitl_util import free_udp_port

    gcs_port_sock = free_udp_port()
    gcs_port = gcs_port_sock.getsockname()[1]
    gcs_port_sock.close()
    c = client()
    c.start("--speed", "5", "--mavlink", f"udpin:127.0.0.1:{gcs_port}", tmp_path=tmp_path)
    c.connect()
    gcs = client(sysid=250)
    gcs.peer = ("127.0.0.1", gcs_port)
    # The ground station speaks first (udpin learns its address), then gets telemetry and ACKs.
    gcs.send(gcs.packer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    gcs.wait(lambda: "HEARTBEAT" in gcs.last, 20, "telemetry on the udpin endpoint")
    gcs.wait(lambda: _ready(gcs), 20, "pre-arm")
    assert gcs.command(ARM, 1) == ACC
    c.wait(lambda: c.armed(), 10, "the pilot's link sees the vehicle armed by the GCS")


def test_command_int_takeoff_and_land(client, tmp_path):
    c = client()
    c.start("--speed", "10", tmp_path=tmp_path)
    c.connect()
    c.wait(lambda: _ready(c), 20, "pre-arm")
    assert c.command(ARM, 1) == ACC
    n0 = len(c.log)
    c.send(
        c.packer.mav.command_int_encode(
            1,
            1,
            mavlink.MAV_FRAME_GLOBAL,
            mavlink.MAV_CMD_NAV_TAKEOFF,
            0,
            0,
            math.nan,
            0,
            0,
            math.nan,
            0,
            0,
            HOME_ALT_M + 3.0,
        )
    )
    c.wait(
        lambda: any(
            m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_NAV_TAKEOFF for _, m in c.log[n0:]
        ),
        10,
        "takeoff ACK",
    )
    c.wait(lambda: -c.position().z > 2.9, 30, "3 m")
    c.send(c.packer.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    c.wait(
        lambda: (
            c.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND and not c.armed()
        ),
        40,
        "landed and disarmed",
    )


def test_lockstep_without_echoes_falls_back_to_real_time(client, tmp_path):
    truth = tmp_path / "truth.jsonl"
    c = client()
    c.start("--lockstep", "--truth", str(truth), tmp_path=tmp_path)
    c.connect()
    c.stream = (0.0, 0.0, 0.0)
    c.wait_vehicle_s(1.0)
    c.stream = None  # stop echoing: the sim must not freeze
    t_stop = c.vehicle_ms
    c.wait(lambda: c.vehicle_ms > t_stop + 1000, 20, "vehicle time advancing without echoes")
    c.proc.terminate()
    assert c.proc.wait(timeout=20) == 0
    assert read_truth(truth)[-1]["link"]["lockstep_idle"] > 0


def test_bench_sitl_reports_its_figures():
    from plume_pilot.bench.sitl import bench_sitl

    r = bench_sitl(speed=20.0, duration_s=3.0)
    assert r["exit_code"] == 0 and r["sim_s"] == pytest.approx(3.0)
    assert r["setpoints_received"] > 0 and r["messages_received_by_client"] > 100
    assert r["real_time_factor"] > 0 and r["wall_s"] > 0
    assert set(r) >= {"speed_requested", "kept_up", "sitl_cpu_s", "setpoint_rate_sim_hz"}


def test_garbage_datagrams_over_udp_do_not_disturb_the_vehicle(client, tmp_path):
    import random

    truth = tmp_path / "truth.jsonl"
    c = client()
    c.start("--speed", "5", "--truth", str(truth), tmp_path=tmp_path)
    c.connect()
    rnd = random.Random(3)
    good = c.packer.pack(c.packer.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
    for i in range(2000):
        if i % 2:
            data = bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 280)))
        else:
            f = bytearray(good)
            f[rnd.randrange(len(f))] ^= 1 << rnd.randrange(8)
            data = bytes(f)
        c.sock.sendto(data, c.peer)
        if i % 100 == 99:  # let the SITL poll (it reads between steps) before the next burst
            t = c.vehicle_ms
            c.wait(lambda: c.vehicle_ms >= t + 50, 10, "vehicle time advancing")  # noqa: B023
    c.wait(lambda: _ready(c), 20, "pre-arm")
    assert not c.armed()
    assert c.command(ARM, 1) == ACC  # still answering
    c.proc.terminate()
    assert c.proc.wait(timeout=20) == 0
    final = read_truth(truth)[-1]
    assert final["link"]["rx_bad_frames"] >= 1900
    assert final["counters"].get("handler_errors", 0) == 0


def test_endpoint_that_cannot_bind_closes_its_socket(monkeypatch):
    import socket

    from sim.sitl import link

    made = []

    class Recording(socket.socket):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

    monkeypatch.setattr(link.socket, "socket", Recording)
    # 192.0.2.1 (TEST-NET-1) is not an address of this host: bind fails locally, no traffic.
    with pytest.raises(OSError, match="udpin:192.0.2.1:14550"):
        link.UdpEndpoint("udpin:192.0.2.1:14550")
    assert len(made) == 1 and made[0].fileno() == -1  # closed, not leaked


def test_bench_sitl_cleans_up_when_the_sitl_cannot_start(monkeypatch, tmp_path):
    import socket
    import tempfile

    from plume_pilot.bench import sitl as bench_sitl_mod

    made = []

    class Recording(socket.socket):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

    def no_start(*_a, **_kw):
        raise OSError("cannot start")

    monkeypatch.setattr(bench_sitl_mod.socket, "socket", Recording)
    monkeypatch.setattr(bench_sitl_mod.subprocess, "Popen", no_start)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with pytest.raises(OSError, match="cannot start"):
        bench_sitl_mod.bench_sitl(speed=20.0, duration_s=1.0)
    assert list(tmp_path.iterdir()) == []  # no truth file left behind
    assert len(made) == 1 and made[0].fileno() == -1  # socket closed
