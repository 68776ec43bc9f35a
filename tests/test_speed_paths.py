"""The flight loop's fast paths give what the plain code they replace gives, exactly: a
full-loop flight must stay the same flight for the same seed however fast it is flown."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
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
