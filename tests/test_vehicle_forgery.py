"""Forged frames must not fly the vehicle: a far-future time_boot_ms neither moves the
vehicle clock nor counts as data (it used to jump vehicle time by 1e6 s and declare the
link lost); only the autopilot locked on (sysid and compid of its first HEARTBEAT) is
listened to; with a signing key the pilot signs what it sends and drops unsigned or
wrongly signed frames, including against the bundled SITL run with --signing-key."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest
from sitl_util import stop_process
from test_vehicle_datagrams import Probe
from test_vehicle_decode import heartbeat, position
from test_vehicle_mavlink import MiniAutopilot, wait_for

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as ml  # noqa: E402

from plume_common.signing import key_from_passphrase  # noqa: E402
from plume_pilot.vehicle.base import Mode  # noqa: E402
from plume_pilot.vehicle.mavlink import ManualClock, MavlinkVehicle, VehicleClock, decode  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PASSPHRASE = "plume-pilot test key"
KEY = key_from_passphrase(PASSPHRASE)
OTHER = key_from_passphrase("not the key")


# ------------------------------------------------------------------ clock jumps (pure)
def _steady(vc: VehicleClock, n: int = 20, t0: float = 100.0, mono0: float = 0.0) -> tuple[float, float]:
    for k in range(n):
        vc.update(t0 + k * 0.05, mono0 + k * 0.05)
    return t0 + (n - 1) * 0.05, mono0 + (n - 1) * 0.05


def test_one_far_future_stamp_is_ignored():
    vc = VehicleClock(ManualClock())
    t, mono = _steady(vc)
    ratio = vc.ratio
    assert not vc.update(t + 1e6, mono + 0.01)
    assert vc.t_s == pytest.approx(t) and vc.ratio == ratio and vc.reboots == 0
    assert vc.update(t + 0.05, mono + 0.05)  # the real clock goes on
    assert vc.t_s == pytest.approx(t + 0.05)


def test_forged_future_stamps_among_real_ones_are_never_believed():
    vc = VehicleClock(ManualClock())
    t, mono = _steady(vc)
    for k in range(1, 200):  # 10 s of host time: a forger sends every other frame
        assert not vc.update(1e6 + k * 0.05, mono + k * 0.05 - 0.001)
        assert vc.update(t + k * 0.05, mono + k * 0.05)
    assert vc.t_s == pytest.approx(t + 199 * 0.05)


def test_a_real_forward_jump_is_believed_once_it_persists():
    vc = VehicleClock(ManualClock())
    t, mono = _steady(vc)
    accepted = [vc.update(t + 60.0 + k * 0.05, mono + k * 0.05) for k in range(1, 15)]
    assert accepted[0] is False and accepted[-1] is True and vc.reboots == 0
    assert vc.t_s == pytest.approx(t + 60.0 + 14 * 0.05)


def test_data_with_a_forged_stamp_is_not_taken():
    st, vc = decode.VehicleState(), VehicleClock(ManualClock())
    decode.apply(st, heartbeat(), 0.0, vc, 245)
    decode.apply(st, position(10_000, (1.0, 2.0, -3.0)), 0.0, vc, 245)
    assert not decode.apply(st, position(10_000 + 10**9, (50.0, 50.0, -50.0)), 0.01, vc, 245)
    assert st.pos == (1.0, 2.0, -3.0) and st.pos_t == pytest.approx(10.0) and vc.t_s == pytest.approx(10.0)


def test_only_the_locked_autopilot_component_counts():
    st, vc = decode.VehicleState(), VehicleClock(ManualClock())
    assert not decode.apply(st, position(1_000), 0.0, vc, 245)  # nothing before the lock
    decode.apply(st, heartbeat(src=1, comp=1), 0.0, vc, 245)
    # Same system, another component (a camera, a second autopilot instance, a forger).
    assert not decode.apply(st, heartbeat(custom_mode=6 << 16, src=1, comp=2), 0.1, vc, 245)
    assert not decode.apply(st, position(2_000, (9.0, 9.0, -9.0), src=1, comp=2), 0.1, vc, 245)
    assert st.mode is Mode.HOLD and st.pos is None and vc.t_s is None
    assert decode.apply(st, position(2_000, src=1, comp=1), 0.1, vc, 245)


# ------------------------------------------------------------------ over loopback
@pytest.fixture
def pilot_and_ap():
    v = MavlinkVehicle("udpin:127.0.0.1:0")
    port = v.open()
    ap = MiniAutopilot(port, "px4").start()
    try:
        v.connect(timeout_s=10)
        yield v, ap, port
    finally:
        v.close()
        ap.stop()


def test_forged_far_future_frame_does_not_end_the_flight(pilot_and_ap):
    v, ap, port = pilot_and_ap
    assert wait_for(lambda: v.clock.measured)
    forger = ml.MAVLink(None, srcSystem=1, srcComponent=1)  # same ids, no signing on this link
    frame = forger.local_position_ned_encode(
        int((ap.t() + 1e6) * 1000) & 0xFFFFFFFF, 99.0, 99.0, -99.0, 0, 0, 0
    ).pack(forger)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(frame, ("127.0.0.1", port))
        t = ap.t()
        assert wait_for(lambda: ap.t() > t + 2.0)
    tel = v.telemetry()
    assert abs(tel.t_s - ap.t()) < 1.0, "vehicle time jumped"
    assert tel.link_ok and tel.position_ned_m == pytest.approx((1.0, 2.0, -3.0))
    assert v.clock.rejected_jumps >= 1


# ------------------------------------------------------------------ signing
def test_signing_key_must_be_32_bytes():
    with pytest.raises(ValueError, match="signing_key: must be 32 bytes"):
        MavlinkVehicle("udpin:127.0.0.1:0", signing_key=b"short")


def _signed(key: bytes | None, future: bool = False):
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5) + (10**12 if future else 0)
    return mav


def test_signed_pilot_drops_unsigned_and_wrongly_signed_frames_and_signs_its_own():
    v = MavlinkVehicle("udpin:127.0.0.1:0", signing_key=KEY)
    probe = Probe(v)
    port = v.open()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:

        def send(mav, name: bytes) -> None:
            s.sendto(mav.named_value_float_encode(0, name, 1.0).pack(mav), ("127.0.0.1", port))

        send(_signed(None), b"UNSIGNED")
        send(_signed(OTHER), b"WRONGKEY")
        send(_signed(OTHER, future=True), b"FORGED")  # must not lock the real sender out
        send(_signed(KEY), b"GOOD")
        assert probe.wait(lambda: "NAMED_VALUE_FLOAT" in probe.types)
        assert probe.types == ["NAMED_VALUE_FLOAT"]
        assert v.link.counters["rejected_signature"] == 3
        # What the pilot sends is signed (the udpin link has learnt our address).
        v._send_heartbeat()
        s.settimeout(5.0)
        data = s.recv(1024)
        assert data[0] == 0xFD and data[2] & ml.MAVLINK_IFLAG_SIGNED
        rx = ml.MAVLink(None)
        rx.signing.secret_key = KEY
        (m,) = rx.parse_buffer(data)
        assert m.get_type() == "HEARTBEAT"
    finally:
        s.close()
        v.close()


def test_signed_pilot_flies_a_signed_sitl(tmp_path):
    """The bundled SITL with --signing-key ignores unsigned commands; the signed pilot's
    commands are acknowledged and obeyed."""
    v = MavlinkVehicle("udpin:127.0.0.1:0", signing_key=KEY)
    port = v.open()
    err = open(tmp_path / "sitl.err", "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "plume_pilot.cli",
            "sitl",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--speed",
            "5",
            "--duration",
            "120",
            "--signing-key",
            PASSPHRASE,
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=err,
    )
    try:
        v.connect(timeout_s=20)
        assert v.telemetry().link_ok and v.telemetry().position_ned_m is not None
        assert wait_for(lambda: v.telemetry().ready_to_arm, 20)
        v.arm()
        assert v.telemetry().armed
        assert v.link.counters["rejected_signature"] == 0
    finally:
        v.close()
        stop_process(proc, 10.0)
        err.close()
