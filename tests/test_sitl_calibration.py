"""MAV_CMD_PREFLIGHT_CALIBRATION (sim/sitl/calibration.py): each flavour's answer, and PX4's
QGroundControl progress strings in sim time (sim/sitl/CONTRACT.md "Preflight calibration").
In process, pymavlink."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness, scenario

CAL = mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


def _texts(h: Harness, since_s: float = -1.0) -> list[tuple[float, str]]:
    return [(t, m.text) for t, m in h.messages("STATUSTEXT", since_s)]


def test_px4_gyro_calibration_prints_the_qgc_sequence_and_rejects_while_busy():
    h = Harness(scenario(), "px4")
    h.run(2.0)
    t0 = h.ap.t_s
    assert h.command(CAL, 1) == ACCEPTED
    assert h.command(CAL, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # worker busy
    h.run(2.0)
    cal = [(t, s) for t, s in _texts(h, t0) if s.startswith("[cal]")]
    assert [s for _, s in cal] == (
        ["[cal] calibration started: 2 gyro"]
        + [f"[cal] progress <{n * 12 * 100 // 250}>" for n in range(1, 21)]
        + ["[cal] calibration done: gyro"]
    )
    assert cal[-1][0] - t0 == pytest.approx(1.0, abs=0.02)  # 250 samples at 250 Hz
    assert h.command(CAL, 1) == ACCEPTED  # free again after the 0.6 s propagation pause


def test_px4_level_calibration_and_the_answers_of_the_rest():
    h = Harness(scenario(), "px4")
    h.run(2.0)
    t0 = h.ap.t_s
    assert h.command(CAL, 0, 0, 0, 0, 2) == ACCEPTED
    h.run(1.5)
    assert [s for _, s in _texts(h, t0) if s.startswith("[cal]")] == [
        "[cal] calibration started: 2 level",
        "[cal] progress <0>",
        "[cal] progress <20>",
        "[cal] progress <40>",
        "[cal] progress <60>",
        "[cal] progress <80>",
        "[cal] progress <100>",
        "[cal] calibration done: level",
    ]
    assert h.command(CAL, 0, 0, 0, 0) == ACCEPTED  # all zero: "RC calibration ended"
    assert h.command(CAL, 0, 1) == mavlink.MAV_RESULT_UNSUPPORTED  # mag: not modelled
    assert h.command(CAL, 0, 0, 0, 0, 0, 0, 3) == mavlink.MAV_RESULT_UNSUPPORTED  # temperature


def test_px4_calibration_is_refused_while_armed():
    h = Harness(scenario(), "px4")
    h.arm_and_takeoff()
    assert h.command(CAL, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert not any(s.startswith("[cal]") for _, s in _texts(h))


def test_ardupilot_gyro_and_baro_answer_at_once_and_armed_fails():
    h = Harness(scenario(), "ardupilot")
    h.run(2.0)
    assert h.command(CAL, 1) == ACCEPTED
    t0 = h.ap.t_s
    assert h.command(CAL, 0, 0, 1) == ACCEPTED
    assert [s for _, s in _texts(h, t0)] == [
        "Updating barometer calibration",
        "Barometer calibration complete",
    ]
    assert h.command(CAL, 0, 0, 0, 0, 1) == mavlink.MAV_RESULT_UNSUPPORTED  # full accel: not modelled
    h.arm_and_takeoff()
    assert h.command(CAL, 1) == mavlink.MAV_RESULT_FAILED
    assert "Disarm to allow calibration" in h.ap.statustexts
