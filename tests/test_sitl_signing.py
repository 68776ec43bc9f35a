"""MAVLink 2 signing: with --signing-key, unsigned or wrongly signed commands are ignored
and counted; correctly signed ones work; the vehicle signs what it sends."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import UdpClient, read_truth

from plume_common.signing import key_from_passphrase
from sim.sitl.link import Codec, Packer

KEY = key_from_passphrase("plume-pilot test key")
OTHER = key_from_passphrase("not the key")


def _arm_msg(p: Packer):
    return p.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def test_codec_accepts_signed_rejects_unsigned_wrong_key_and_replay():
    rx = Codec(KEY)
    good = Packer(255, 190, KEY)
    frame = good.pack(_arm_msg(good))
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
    (m,) = rx.feed(frame)
    assert m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert rx.feed(frame) == []  # replay: same timestamp
    unsigned = Packer(255, 190)
    assert rx.feed(unsigned.pack(_arm_msg(unsigned))) == []
    wrong = Packer(255, 190, OTHER)
    assert rx.feed(wrong.pack(_arm_msg(wrong))) == []
    assert rx.counters["rejected_signature"] == 3 and rx.counters["frames"] == 1


def test_forged_frame_with_future_timestamp_does_not_lock_out_the_real_sender():
    rx = Codec(KEY)
    forger = Packer(255, 190, OTHER)
    forger.mav.signing.timestamp += 10**12  # far in the future
    assert rx.feed(forger.pack(_arm_msg(forger))) == []
    good = Packer(255, 190, KEY)
    (m,) = rx.feed(good.pack(_arm_msg(good)))
    assert m.get_type() == "COMMAND_LONG"


def test_unsigned_codec_without_key_still_reads_signed_traffic():
    good = Packer(1, 1, KEY)
    (m,) = Codec().feed(good.pack(good.mav.heartbeat_encode(2, 12, 0, 0, 3)))
    assert m.get_type() == "HEARTBEAT"


@pytest.fixture
def clients():
    made: list[UdpClient] = []
    yield made
    for c in made:
        c.close()


def test_sitl_with_signing_key_ignores_unsigned_commands_and_obeys_signed(clients, tmp_path):
    truth = tmp_path / "truth.jsonl"
    plain = UdpClient()
    signed = UdpClient(signing_key=KEY, sysid=254)
    clients.extend([plain, signed])
    plain.start(
        "--speed",
        "5",
        "--signing-key",
        "plume-pilot test key",
        "--truth",
        str(truth),
        "--mavlink",
        f"udpout:127.0.0.1:{signed.port}",
        tmp_path=tmp_path,
    )
    signed.proc = None  # owned by `plain`
    plain.connect()
    signed.connect()
    plain.wait(lambda: plain.vehicle_ms > 2000, 20, "past pre-arm")
    # The vehicle signs everything it sends.
    hb = plain.last["HEARTBEAT"]
    assert hb.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED
    # Unsigned: ignored, no ACK, not armed (wait 2 s of vehicle time for anything to happen).
    for _ in range(3):
        plain.send(_arm_msg(plain.packer))
    t0 = plain.vehicle_ms
    plain.wait(lambda: plain.vehicle_ms > t0 + 2000, 20, "2 s of vehicle time")
    assert not any(m.get_type() == "COMMAND_ACK" for _, m in plain.log)
    assert not plain.armed()
    # Signed with the right key: obeyed.
    signed.pump(0)  # catch up on what arrived meanwhile
    assert signed.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    plain.wait(lambda: plain.armed(), 10, "armed heartbeat")
    plain.proc.terminate()
    assert plain.proc.wait(timeout=20) == 0
    final = read_truth(truth)[-1]
    assert final["link"]["rx_rejected_signature"] >= 3
    assert final["counters"].get("ack_0", 0) == 1  # exactly the one signed ARM was answered
