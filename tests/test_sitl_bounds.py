"""Long runs cannot exhaust memory and odd numbers cannot kill the truth file: the kept
STATUSTEXT history is bounded (newest kept, drops counted), and a NaN or infinity in a
truth record is written as null (strict JSON) instead of crashing the writer."""

from __future__ import annotations

import io
import json
import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_util import Harness

from sim.sitl.io_loop import TruthWriter
from sim.sitl.outputs import STATUSTEXT_KEEP


def test_statustext_history_is_bounded_and_keeps_the_newest():
    h = Harness()
    n = STATUSTEXT_KEEP + 250
    for i in range(n):  # each refused PARAM_SET sends (and keeps) a STATUSTEXT
        h.send(h.cli.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 1000.0 + i, mavlink.MAV_PARAM_TYPE_REAL32))
    texts = h.ap.statustexts
    assert len(texts) == STATUSTEXT_KEEP
    assert h.ap.counters["rx_param_rejected"] == n
    assert h.ap.counters["statustexts_dropped"] == n - STATUSTEXT_KEEP
    # Every one was still sent; only the kept history is bounded.
    assert len(h.messages("STATUSTEXT")) == n
    assert all("MPC_XY_VEL_MAX" in t for t in texts)


def test_truth_writer_writes_nan_and_inf_as_null():
    buf = io.StringIO()
    w = TruthWriter(buf)
    w(
        {
            "type": "state",
            "t_s": 1.0,
            "odour": math.nan,
            "ned_m": [math.inf, -math.inf, 0.5],
            "nested": {"x": np.float64("nan"), "y": (1.0, math.nan)},
            "n": np.int64(3),
            "a": np.array([1.0, np.inf]),
        }
    )
    w({"type": "final", "closest_approach_m": float("inf")})
    lines = buf.getvalue().splitlines()
    recs = [
        json.loads(line, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c))) for line in lines
    ]  # strict: no NaN/Infinity tokens
    assert recs[0] == {
        "type": "state",
        "t_s": 1.0,
        "odour": None,
        "ned_m": [None, None, 0.5],
        "nested": {"x": None, "y": [1.0, None]},
        "n": 3,
        "a": [1.0, None],
    }
    assert recs[1] == {"type": "final", "closest_approach_m": None}


def test_a_nan_in_a_live_state_record_does_not_stop_the_truth_file(monkeypatch):
    buf = io.StringIO()
    h = Harness()
    h.ap.truth.sink = TruthWriter(buf)
    monkeypatch.setattr(h.ap.odour, "now", lambda: math.nan)  # a sensor model gone wrong
    h.run(1.0)
    states = [json.loads(x) for x in buf.getvalue().splitlines() if '"state"' in x]
    assert len(states) >= 3 and all(s["odour"] is None for s in states)
