"""The flight loop's fast paths give what the plain code they replace gives, exactly: a
full-loop flight must stay the same flight for the same seed however fast it is flown."""

from __future__ import annotations

import dataclasses
import functools
import sys

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from plume_pilot.campaign import load_campaign
from plume_pilot.mission import Sample, sample_values
from sim.sitl.world import World


def test_sample_values_are_asdicts_values():
    s = Sample(
        t_s=1.25, phase="SEARCH", nav_phase="surge", pos_t_s=np.float64(1.2), north_m=-3.5,
        east_m=2.0, down_m=-2.0, vn_m_s=0.1, ve_m_s=-0.2, vd_m_s=0.0, odour=np.float64(7.5),
        odour_peak=9.0, odour_age_s=0.04, detected=True, wind_n_m_s=1.0, wind_e_m_s=0.05,
        cmd_n_m_s=-0.3, cmd_e_m_s=0.0, cmd_d_m_s=0.0, mode="OFFBOARD", battery_pct=93.0, t_c_s=float("nan"),
    )  # fmt: skip
    fast, plain = sample_values(s), list(dataclasses.asdict(s).values())
    assert [type(v) for v in fast] == [type(v) for v in plain]
    assert [repr(v) for v in fast] == [repr(v) for v in plain]


def _meandering_gusty_world(seed: int) -> World:
    camp = load_campaign("missions/campaign/field.yaml", seed=9500)
    flight = next(f for f in camp.flights() if f.cell["meander_amplitude_m_s"] > 0)
    sc = flight.scenario
    wind = dataclasses.replace(sc.world.wind, gust_amplitude=0.3, gust_count=20)
    sc = dataclasses.replace(sc, world=dataclasses.replace(sc.world, wind=wind))
    w_ss, s_ss = np.random.SeedSequence(seed).spawn(2)
    return World(sc, np.random.default_rng(w_ss), np.random.default_rng(s_ss))


def test_the_worlds_kept_mean_wind_is_the_mean_wind_at_that_time():
    world = _meandering_gusty_world(3)
    assert world.wind.gust_start_s.shape[1] > 0 and world.wind.params.meander_amplitude_m_s > 0
    seen = set()
    for t in [0.0, 0.0, 0.01, 0.01, 0.0, 7.3, 7.3, 12.0, 7.3, 55.5, 55.5, 0.01]:
        m = world.wind.mean(t)[0]
        want = world.frame.vec_to_ned(float(m[0]), float(m[1]))
        assert world.mean_wind_ned(t) == want
        seen.add(want)
    assert len(seen) > 4  # the times asked give different winds: a stale answer would show


def test_mavlink_frames_carry_the_reference_checksum():
    # fastcrc is a dependency: pymavlink's fast checksum is the one in use, and it is the
    # checksum of its pure-Python reference, so every frame is byte for byte the same.
    assert mavlink.x25crc is mavlink._x25crc_fast
    rng = np.random.default_rng(0)
    for n in (0, 1, 17, 60, 255):
        buf = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert mavlink._x25crc_fast(buf).crc == mavlink._x25crc_slow(buf).crc
        crc = mavlink._x25crc_fast(buf)
        crc.accumulate(bytearray(b"\x2a"))
        assert crc.crc == mavlink._x25crc_slow(buf + b"\x2a").crc
    mav = mavlink.MAVLink(None, 1, 1)
    frame = mavlink.MAVLink_local_position_ned_message(1234, 1.5, -2.0, -2.0, 0.3, 0.0, 0.1).pack(mav)
    parsed = mavlink.MAVLink(None, 255, 190).parse_buffer(frame)
    assert parsed and parsed[0].get_type() == "LOCAL_POSITION_NED"


@pytest.mark.parametrize("seed", [0, 1])
def test_two_worlds_of_one_seed_agree_with_and_without_the_kept_wind(seed):
    a, b = _meandering_gusty_world(seed), _meandering_gusty_world(seed)
    for k in range(1, 400):
        t = k * 0.01
        a.advance_to(t)
        b.advance_to(t)
        a.mean_wind_ned(t)  # asked twice in a step, as the estimator and the vehicle do
        b._mean_t_s = None  # b never answers from what it kept
        assert a.wind_at_vehicle_ned(t) == b.wind_at_vehicle_ned(t)
        assert a.mean_ne == b.mean_ne


def _frames_of_a_flight(rng: np.random.Generator, tx) -> list[bytes]:
    """Frames of the kinds the pilot receives (v2, one v1), with random fields, packed by
    ``tx`` (signed if it signs: then each call's frames carry new timestamps)."""
    u = lambda: float(rng.normal())  # noqa: E731
    msgs = [
        mavlink.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3),
        mavlink.MAVLink_local_position_ned_message(1234, u(), u(), u(), u(), 0.0, u()),
        mavlink.MAVLink_named_value_float_message(1500, b"ODOR", u()),
        mavlink.MAVLink_statustext_message(6, b"Takeoff detected", 0, 0),
        mavlink.MAVLink_battery_status_message(0, 0, 1, 2500, [12000] + [65535] * 9, 100, -1, -1, 93),
        mavlink.MAVLink_sys_status_message(1, 2, 3, 200, 12000, 100, 93, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_timesync_message(0, int(rng.integers(1, 2**40))),
        mavlink.MAVLink_wind_cov_message(int(rng.integers(0, 2**40)), u(), u(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_attitude_message(99, u(), u(), u(), 0.0, 0.0, 0.0),
    ]
    out = []
    for m in msgs:
        out.append(bytes(m.pack(tx)))
        tx.seq = (tx.seq + 1) % 256
    out.append(bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(tx, force_mavlink1=True)))
    return out


def _datagram(rng: np.random.Generator, frames: list[bytes]) -> bytes:
    """Whole frames, and now and then what a real link brings: garbage between or before
    them, a flipped byte (CRC), an unknown message id, bad incompat flags, a cut end."""
    parts = []
    # in the order packed, as a link sends them (a signed frame older than one seen is refused)
    for k in sorted(rng.choice(len(frames), int(rng.integers(1, 5)), replace=False)):
        f = bytearray(frames[k])
        r = rng.random()
        if r < 0.1:
            # within header and payload (a flip in a signature's timestamp would lock the
            # stream out for good in pymavlink's check, leaving no signed frame to compare)
            f[int(rng.integers(1, f[1] + 6))] ^= 0x5A
        elif r < 0.15 and f[0] == 0xFD:
            f[7:10] = b"\xff\xff\xff"  # unknown msgid: pymavlink keeps it as MAVLink_unknown
        elif r < 0.2 and f[0] == 0xFD:
            f[2] |= 0x04
        parts.append(bytes(f))
        if rng.random() < 0.1:
            parts.append(rng.integers(0, 256, int(rng.integers(1, 8)), dtype=np.uint8).tobytes())
    data = b"".join(parts)
    if rng.random() < 0.15:
        data = data[: int(rng.integers(1, len(data) + 1))]
    return data


def _reference_parse(mav, data: bytes) -> tuple[list, bool]:
    """The datagram parse the fast path replaced (Link.parse_datagram on parse_buffer)."""
    from plume_pilot.vehicle.mavlink.link import _reset_parser

    _reset_parser(mav)
    try:
        msgs = mav.parse_buffer(data) or []
        return msgs, mav.buf_len() > 0
    finally:
        _reset_parser(mav)


def _view(m) -> tuple:
    d = {k: v for k, v in m.__dict__.items() if k != "_header"}
    h = m._header.__dict__ if getattr(m, "_header", None) is not None else None
    return type(m).__name__, repr(sorted(d.items())), repr(h), bytes(m.get_msgbuf())


@pytest.mark.parametrize("signing_key", [None, bytes(range(32))])
def test_the_pilots_datagram_parse_is_pymavlinks(signing_key):
    from plume_common.mavlink_frames import parse_frames

    rng = np.random.default_rng(7)
    tx = mavlink.MAVLink(None, 1, 1)
    if signing_key is not None:
        tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.timestamp = signing_key, True, 1_000
    fast, ref = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 255, 190)
    for mav in (fast, ref):
        mav.robust_parsing = True
        if signing_key is not None:
            mav.signing.secret_key = signing_key
    kinds = set()
    for _ in range(3000):
        data = _datagram(rng, _frames_of_a_flight(rng, tx))
        got, want = parse_frames(fast, data), _reference_parse(ref, data)
        assert got[1] == want[1], data.hex()
        assert [_view(m) for m in got[0]] == [_view(m) for m in want[0]], data.hex()
        kinds.update(type(m).__name__ for m in want[0])
        kinds.update(str(getattr(m, "reason", ""))[:20] for m in want[0])
        kinds.add(f"cut={want[1]}")
    for k in ("total_bytes_received", "total_packets_received", "total_receive_errors"):
        assert getattr(fast, k) == getattr(ref, k), k
    assert fast.signing.__dict__ == ref.signing.__dict__
    # every case was met: good frames, bad CRC, bad prefix, unknown id, bad flags, a cut end
    assert {"MAVLink_bad_data", "MAVLink_unknown", "MAVLink_heartbeat_message", "cut=True"} <= kinds
    assert {"Bad prefix", "invalid incompat_fla"} <= kinds
    assert any(k.startswith("invalid MAVLink CRC") for k in kinds)
    if signing_key is not None:
        assert fast.signing.goodsig_count > 1000 and "Invalid signature" in kinds


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_sitl_worlds_scalar_mean_wind_is_the_wind_fields(seed):
    gusty = _meandering_gusty_world(seed)
    camp = load_campaign("missions/campaign/field.yaml", seed=9500)
    calm_sc = camp.flight(0).scenario  # no gust, no meander: U and a signed zero
    w_ss, s_ss = np.random.SeedSequence(seed).spawn(2)
    calm = World(calm_sc, np.random.default_rng(w_ss), np.random.default_rng(s_ss))
    assert calm.wind.params.meander_amplitude_m_s == 0 and gusty.wind.params.meander_amplitude_m_s > 0
    rng = np.random.default_rng(seed)
    ts = np.concatenate([np.arange(0, 3000) * 0.01, rng.uniform(0, 4000, 3000), gusty.wind.gust_start_s[0]])
    ts = np.concatenate([ts, gusty.wind.gust_start_s[0] + gusty.wind.gust_hold_s[0]])  # gust edges
    active = 0
    for world in (gusty, calm):
        for t in ts.tolist():
            want = world.wind.mean(t)[0]
            got = world._mean_uv(t)
            assert repr(got) == repr((float(want[0]), float(want[1]))), t
            active += world is gusty and got[0] != world.wind.params.mean_speed_m_s
    assert active > 100  # gusts were on at many of the times asked


def test_the_sitls_codec_counts_and_keeps_what_its_byte_parser_did():
    from sim.sitl.link import Codec

    rng = np.random.default_rng(11)
    tx = mavlink.MAVLink(None, 255, 190)
    fast, ref = Codec(), Codec()
    for _ in range(2000):
        data = _datagram(rng, _frames_of_a_flight(rng, tx))
        want, cut = _reference_parse(ref.parser, data)  # the parse Codec.feed used to make
        ref.counters["bad_frames"] += cut
        kept = []
        for m in want:
            bad = m.get_type() == "BAD_DATA"
            if bad or isinstance(m, mavlink.MAVLink_unknown):
                sig = bad and "signature" in str(m.reason)
                key = "rejected_signature" if sig else ("bad_frames" if bad else "unknown_msgid")
                ref.counters[key] += 1
            else:
                ref.counters["frames"] += 1
                ref._count_source(m)
                kept.append(m)
        assert [_view(m) for m in fast.feed(data)] == [_view(m) for m in kept]
    assert fast.counters == ref.counters and fast.sources == ref.sources
    assert fast.counters["frames"] > 1000 and fast.counters["bad_frames"] > 100


# The SITL as `python -m sim.sitl`, but reading its input at every step, as it did before
# lockstep read it only when the echoes hold it back.
_EVERY_STEP_SITL = (
    sys.executable,
    "-c",
    "import sys\n"
    "from sim.sitl import io_loop\n"
    "io_loop.Runner._lockstep_must_poll = lambda self, step_us: True\n"
    "from sim.sitl.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n",
)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_lockstep_sitl_reading_its_input_when_held_flies_the_flight_it_flew_reading_every_step(
    tmp_path, monkeypatch, autopilot
):
    from plume_pilot import demo
    from sim.sitl.process import SitlProcess

    m = yaml.safe_load(demo.DEMO_MISSION.read_text())
    m["max_mission_time_s"] = 25.0
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(m))
    fly = functools.partial(
        demo.run_demo, mission, demo.DEMO_SCENARIO, autopilot=autopilot, seed=3, plot=False
    )
    lazy = fly(out_dir=tmp_path / "lazy", quiet=True)
    monkeypatch.setattr(demo, "SitlProcess", functools.partial(SitlProcess, command=_EVERY_STEP_SITL))
    every = fly(out_dir=tmp_path / "every", quiet=True)
    a, b = tmp_path / "lazy", tmp_path / "every"
    assert lazy["pilot"]["samples"] > 100
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    ta, tb = ((d / "truth.jsonl").read_text().splitlines() for d in (a, b))
    assert ta[:-1] == tb[:-1] and len(ta) > 100
    for f in (lazy["truth_final"], every["truth_final"]):
        assert f["link"]["lockstep_idle"] == 0
        f["link"].pop("wall_s")
    assert lazy["truth_final"] == every["truth_final"]
