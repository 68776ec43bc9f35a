"""Odour sensors as real ones respond: asymmetric rise/decay integrated exactly, the presets
(ideal, pid, mox) in the SITL scenario and the mission, and the detector's rising-edge
compensation of a slow sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sitl_util import bad_scenario_stderr, write_scenario

from plume_common.dataconf import ConfigError
from plume_common.errors import ParameterError
from plume_common.sensor_presets import ODOUR_PRESETS, T90_PER_TAU
from plume_pilot.detector import DetectorParams, OdourDetector
from plume_pilot.mission import mission_from_dict
from sim.sitl import SensorParams
from sim.sitl.sensor import OdourResponse


def _run(resp: OdourResponse, conc: dict, c_of_t, update_times, read_times) -> dict[float, float]:
    """Drive ``resp``: the concentration changes only at update times (as the plume steps)."""
    out = {}
    events = sorted([(t, 0) for t in update_times] + [(t, 1) for t in read_times])
    for t, kind in events:
        if kind == 0:
            conc["v"] = c_of_t(t)
            resp.update(t)
        else:
            out[t] = resp.read(t)
    return out


def test_asymmetric_response_is_integrated_exactly_whatever_the_read_spacing():
    # Piecewise-constant exposure: steps every 0.1 s, a puff from 1 s to 2.5 s.
    def c_of_t(t: float) -> float:
        return 3.0 if 1.0 - 1e-9 <= t < 2.5 - 1e-9 else 0.0

    updates = [k * 0.1 for k in range(60)]
    reads_a = [k * 0.05 for k in range(120)]
    reads_b = [k * 0.0137 for k in range(430)]
    ca, cb = {"v": 0.0}, {"v": 0.0}
    a = _run(OdourResponse(lambda: ca["v"], rise_s=1.0, decay_s=5.0), ca, c_of_t, updates, reads_a)
    b = _run(OdourResponse(lambda: cb["v"], rise_s=1.0, decay_s=5.0), cb, c_of_t, updates, reads_b)

    def exact(t: float) -> float:
        if t < 1.0:
            return 0.0
        if t < 2.5:
            return 3.0 * (1 - math.exp(-(t - 1.0) / 1.0))
        peak = 3.0 * (1 - math.exp(-1.5))
        return peak * math.exp(-(t - 2.5) / 5.0)

    for t, y in {**a, **b}.items():
        if abs(t - 1.0) > 1e-6 and abs(t - 2.5) > 1e-6:
            assert y == pytest.approx(exact(t), abs=1e-12), t
    # The same instants read from either schedule agree exactly.
    for t in set(a) & set(b):
        assert a[t] == b[t]


@pytest.mark.parametrize("name", ["pid", "mox"])
def test_preset_reaches_63_percent_at_its_time_constants(name):
    pre = ODOUR_PRESETS[name]
    c = {"v": 1.0}
    r = OdourResponse(lambda: c["v"], rise_s=pre.rise_s, decay_s=pre.decay_s)
    r.update(0.0)
    assert r.read(pre.rise_s) == pytest.approx(1 - math.exp(-1), abs=1e-12)
    assert r.read(pre.rise_s * T90_PER_TAU) == pytest.approx(0.9, abs=1e-12)
    t_off = 20 * pre.decay_s  # saturated
    r.update(t_off)
    c["v"] = 0.0
    r.update(t_off)
    y0 = r.read(t_off)
    assert r.read(t_off + pre.decay_s) == pytest.approx(y0 * math.exp(-1), rel=1e-12)


def test_symmetric_lag_is_rise_equals_decay_bit_for_bit():
    rng = np.random.default_rng(3)
    cs = rng.uniform(0, 2, 300)
    k = {"i": 0}
    a = OdourResponse(lambda: cs[k["i"]], lag_s=0.4)
    b = OdourResponse(lambda: cs[k["i"]], rise_s=0.4, decay_s=0.4)
    for i in range(300):
        k["i"] = i
        t = 0.05 * i
        a.update(t)
        b.update(t)
        assert a.read(t + 0.01) == b.read(t + 0.01)


def test_scenario_presets_and_overrides():
    thr = 0.0635
    assert SensorParams().odour_time_constants() == (0.0, 0.0)
    assert SensorParams().odour_noise_abs(thr) == 0.0
    assert SensorParams(odour_preset="pid").odour_time_constants() == (0.1, 0.1)
    mox = SensorParams(odour_preset="mox")
    assert mox.odour_time_constants() == (1.0, 5.0)
    assert mox.odour_noise_abs(thr) == pytest.approx(thr / 30)
    assert SensorParams(odour_preset="mox", odour_decay_s=8.0).odour_time_constants() == (1.0, 8.0)
    assert SensorParams(odour_preset="mox", odour_noise=0.0).odour_noise_abs(thr) == 0.0
    assert SensorParams(odour_preset="mox", odour_lag_s=0.5).odour_time_constants() == (0.5, 0.5)
    assert SensorParams(odour_lag_s=0.5).odour_time_constants() == (0.5, 0.5)


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        ({"odour_preset": "nose"}, "odour_preset"),
        ({"odour_rise_s": -0.5}, "odour_rise_s"),
        ({"odour_decay_s": -1.0}, "odour_decay_s"),
        ({"odour_lag_s": 0.5, "odour_rise_s": 1.0}, "odour_lag_s"),
        ({"odour_rise_s": 1.0}, "odour_decay_s"),  # ideal's decay is 0: a rise alone is half a sensor
    ],
)
def test_bad_sensor_keys_are_refused(kw, key):
    with pytest.raises(ParameterError) as e:
        SensorParams(**kw)
    assert e.value.parameter == key


@pytest.mark.parametrize(
    ("text", "needle", "reason"),
    [
        (
            "sensors:\n  odour_preset: nose\n",
            "sensors.odour_preset",
            "must be one of ['ideal', 'pid', 'mox']",
        ),
        ("sensors:\n  odour_rise_s: -1\n  odour_decay_s: 2\n", "sensors.odour_rise_s", "must be >= 0"),
        ("sensors:\n  odour_lag_s: 0.5\n  odour_decay_s: 2\n", "sensors.odour_lag_s", "not both"),
    ],
)
def test_bad_sensor_scenario_exits_2_naming_file_key_and_reason(tmp_path, text, needle, reason):
    path = write_scenario(tmp_path, text)
    err = bad_scenario_stderr(path)
    assert needle in err and reason in err


# ------------------------------------------------------------------ the mission's detector
def test_mission_sensor_keys():
    m = mission_from_dict({"sensor": {"preset": "mox"}})
    assert m.sensor.time_constants() == (1.0, 5.0) and m.sensor.compensates
    m = mission_from_dict({"sensor": {"rise_s": 0.8, "decay_s": 3.0}})
    assert m.sensor.time_constants() == (0.8, 3.0)
    assert mission_from_dict({"sensor": {"preset": "ideal"}}).sensor.compensates is False
    assert mission_from_dict({"sensor": {"lag_s": 0.5}}).sensor.time_constants() == (0.5, 0.5)
    for sensor, key in (
        ({"preset": "nose"}, "sensor.preset"),
        ({"rise_s": -1.0, "decay_s": 1.0}, "sensor.rise_s"),
        ({"lag_s": 0.5, "preset": "mox"}, "sensor.lag_s"),
    ):
        with pytest.raises(ConfigError) as e:
            mission_from_dict({"sensor": sensor}, source="m.yaml")
        assert e.value.key == key and "m.yaml" in str(e.value)


def _mox_readings(c_of_t, t_end_s: float, noise: float, seed: int, rate_hz: float = 20.0):
    """A MOX-preset sensor read at ``rate_hz``, the exposure refreshed at 100 Hz."""
    pre = ODOUR_PRESETS["mox"]
    c = {"v": 0.0}
    rng = np.random.default_rng(seed)
    r = OdourResponse(lambda: c["v"], rise_s=pre.rise_s, decay_s=pre.decay_s, noise=noise, rng=rng)
    out = []
    n_read = round(1 / rate_hz / 0.01)
    for k in range(round(t_end_s / 0.01) + 1):
        t = k * 0.01
        c["v"] = c_of_t(t)
        r.update(t)
        if k % n_read == 0:
            out.append((t, r.read(t)))
    return out


def _first_detection(params: DetectorParams, readings) -> float | None:
    det = OdourDetector(params.with_threshold(1.0))
    for t, y in readings:
        if det.update(np.array([y]), t_s=t)[0]:
            return t
    return None


def test_rising_edge_compensation_detects_a_puff_earlier_on_a_mox_response():
    # A puff of 2 C* from 1 s to 3 s, sensor noise C*/30 (the preset's).
    readings = _mox_readings(lambda t: 2.0 if 1.0 <= t < 3.0 else 0.0, 6.0, 1 / 30, seed=5)
    plain = _first_detection(DetectorParams(), readings)
    told = _first_detection(DetectorParams(preset="mox"), readings)
    assert plain is not None and told is not None
    # Uncompensated: y = 2 (1 - exp(-t/1 s)) reaches 1 after ln 2 = 0.69 s.
    assert plain - 1.0 == pytest.approx(math.log(2.0), abs=0.1)
    assert told - 1.0 < 0.35 < plain - 1.0


def test_rising_edge_compensation_adds_no_false_detection_in_clean_air():
    readings = _mox_readings(lambda t: 0.0, 300.0, 1 / 30, seed=6)
    det = OdourDetector(DetectorParams(preset="mox").with_threshold(1.0))
    hits = sum(bool(det.update(np.array([y]), t_s=t)[0]) for t, y in readings)
    assert hits == 0
    assert float(np.nanmax(det.compensated)) < 1.0


def test_lag_only_detector_is_unchanged():
    # The symmetric compensation: c = y + lag (y - y_prev) / dt, exactly as before.
    det = OdourDetector(DetectorParams(lag_s=0.5).with_threshold(1.0))
    det.update(np.array([0.2]), t_s=0.0)
    det.update(np.array([0.5]), t_s=0.1)
    assert det.compensated[0] == 0.5 + 0.5 * (0.5 - 0.2) / 0.1


# ------------------------------------------------------------------ in the SITL
def test_sitl_mox_readings_are_the_exact_asymmetric_response_of_the_plume():
    from sitl_util import Harness, scenario

    def sc(**sensors):
        base = dict(odour_height_offset_m=2.0)
        return scenario(vehicle_start_ned_m=[0.0, 3.0, 0.0], sensors=SensorParams(**{**base, **sensors}))

    raw = Harness(sc(), seed=4)
    mox = Harness(sc(odour_preset="mox", odour_noise=0.0), seed=4)
    raw.run(30.0)
    mox.run(30.0)
    pick = lambda h: [(t, m.value) for t, m in h.messages("NAMED_VALUE_FLOAT") if m.name == "ODOR"]  # noqa: E731
    c, y = pick(raw), pick(mox)
    assert [t for t, _ in c] == [t for t, _ in y]
    assert max(v for _, v in c) > 10 * raw.ap.world.plume.threshold
    expect, prev = [], 0.0
    for k in range(len(c)):
        if k:
            ck = c[k - 1][1]
            tau = 1.0 if ck > prev else 5.0
            prev = ck + (prev - ck) * math.exp(-0.05 / tau)
        expect.append(prev)
    np.testing.assert_allclose([v for _, v in y], expect, rtol=1e-5, atol=1e-30)
    assert np.array_equal(raw.ap.world.plume.xy, mox.ap.world.plume.xy)


def test_sitl_preset_noise_is_the_presets_fraction_of_the_threshold():
    from sitl_util import Harness, scenario

    s = scenario(sensors=SensorParams(odour_preset="pid"))
    h = Harness(s, seed=2)
    assert h.ap.telemetry.odour_response.noise == pytest.approx(h.ap.world.plume.threshold / 30)
    assert h.ap.telemetry.odour_response.rise_s == 0.1
