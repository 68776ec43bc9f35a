"""The SITL's odour sensor model (sim.sitl.sensor): first-order lag, additive noise, and
defaults that report the plume's concentration exactly, as before the model existed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from sitl_util import Harness, scenario

from plume_common.errors import ParameterError
from sim.sitl import SensorParams
from sim.sitl.sensor import OdourResponse


def _odour(h: Harness) -> list[tuple[float, float]]:
    return [(t, m.value) for t, m in h.messages("NAMED_VALUE_FLOAT") if m.name == "ODOR"]


def _sensor_scenario(**sensors):
    # The vehicle sits on the ground 3 m downwind of the source, its sensor raised to the
    # source's height: it is in the plume without flying, so between plume steps the
    # concentration it sits in is constant.
    base = dict(odour_height_offset_m=2.0)
    return scenario(vehicle_start_ned_m=[0.0, 3.0, 0.0], sensors=SensorParams(**{**base, **sensors}))


# ------------------------------------------------------------------ the response alone
def test_step_response_has_the_time_constant():
    tau, dt, t0 = 0.5, 0.05, 1.0
    now = {"t": 0.0}
    r = OdourResponse(lambda: 1.0 if now["t"] >= t0 - 1e-12 else 0.0, lag_s=tau)
    out = []
    for k in range(101):
        now["t"] = k * dt
        r.update(now["t"])
        out.append(r.read(now["t"]))
    out = np.array(out)
    t = np.arange(101) * dt
    expect = np.where(t >= t0, 1.0 - np.exp(-(t - t0) / tau), 0.0)
    np.testing.assert_allclose(out, expect, atol=1e-12)
    # 63.2 % of the step one time constant after it, 95 % after three.
    assert out[round((t0 + tau) / dt)] == pytest.approx(1 - math.exp(-1), abs=1e-12)
    assert out[round((t0 + 3 * tau) / dt)] == pytest.approx(0.9502, abs=1e-4)
    # Between updates the lag is integrated exactly, not sampled.
    now["t"] = t0 + 0.1234
    r2 = OdourResponse(lambda: 1.0, lag_s=tau)
    r2.update(t0)
    assert r2.read(t0 + 0.1234) == pytest.approx(1 - math.exp(-0.1234 / tau), abs=1e-12)


def test_lag_result_does_not_depend_on_how_often_it_is_read():
    c = {"v": 0.0}
    a = OdourResponse(lambda: c["v"], lag_s=0.3)
    b = OdourResponse(lambda: c["v"], lag_s=0.3)
    rng = np.random.default_rng(1)
    for k in range(200):
        t = k * 0.05
        a.update(t)
        b.update(t)
        for j in range(5):  # a is read often, b only at the updates
            a.read(t + j * 0.01)
        c["v"] = float(rng.uniform(0, 10))
    assert a.read(10.0) == b.read(10.0)


def test_noise_statistics_and_clipping():
    sigma = 0.4
    r = OdourResponse(lambda: 5.0, noise=sigma, rng=np.random.default_rng(7))
    x = np.array([r.read(k * 0.05) for k in range(20000)])
    assert x.mean() == pytest.approx(5.0, abs=4 * sigma / math.sqrt(x.size))
    assert x.std() == pytest.approx(sigma, rel=0.03)
    # At zero concentration half the readings clip to 0, the rest are |N(0, sigma)|.
    z = OdourResponse(lambda: 0.0, noise=sigma, rng=np.random.default_rng(8))
    y = np.array([z.read(0.0) for _ in range(20000)])
    assert y.min() == 0.0
    assert (y == 0).mean() == pytest.approx(0.5, abs=0.02)
    assert y[y > 0].mean() == pytest.approx(sigma * math.sqrt(2 / math.pi), rel=0.03)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="odour_lag_s"):
        OdourResponse(lambda: 0.0, lag_s=-1.0)
    with pytest.raises(ValueError, match="odour_noise"):
        OdourResponse(lambda: 0.0, noise=float("nan"))
    with pytest.raises(ParameterError, match="odour_lag_s"):
        SensorParams(odour_lag_s=-0.1)
    with pytest.raises(ParameterError, match="odour_noise"):
        SensorParams(odour_noise=-1.0)


# ------------------------------------------------------------------ in the SITL
def test_defaults_report_the_concentration_exactly_and_draw_nothing():
    sc = _sensor_scenario()
    h = Harness(sc, seed=3)
    zero = dataclasses.replace(sc.sensors, odour_lag_s=0.0, odour_noise=0.0)
    explicit = Harness(dataclasses.replace(sc, sensors=zero), seed=3)
    seen = 0
    for _ in range(600):  # 6 s, checking every reading against the plume at that instant
        k = len(h.rx)
        h.run(0.01)
        explicit.run(0.01)
        for _, m in h.rx[k:]:
            if m.get_type() == "NAMED_VALUE_FLOAT":
                assert m.value == np.float32(h.ap.odour_now())
                seen += 1
    assert seen == 121  # t = 0, 0.05, ..., 6.0
    assert any(v > 0 for _, v in _odour(h))  # in the plume, not comparing zeros
    # The same bytes for the explicit defaults, every stream (no extra random draw anywhere).
    assert [m.get_msgbuf() for _, m in h.rx] == [m.get_msgbuf() for _, m in explicit.rx]


def test_lagged_readings_are_the_exact_first_order_response_of_the_plume():
    tau = 0.8
    raw = Harness(_sensor_scenario(), seed=4)
    lag = Harness(_sensor_scenario(odour_lag_s=tau), seed=4)
    raw.run(30.0)
    lag.run(30.0)
    c = _odour(raw)  # the concentration at every plume step (20 Hz readings at 20 Hz steps)
    y = _odour(lag)
    assert [t for t, _ in c] == [t for t, _ in y]
    assert max(v for _, v in c) > 10 * raw.ap.world.plume.threshold  # really in the plume
    # Exact discretisation of tau dy/dt = c - y with c held over each plume step.
    expect, prev = [], 0.0
    for k in range(len(c)):
        if k:
            prev = c[k - 1][1] + (prev - c[k - 1][1]) * math.exp(-0.05 / tau)
        expect.append(prev)
    np.testing.assert_allclose([v for _, v in y], expect, rtol=1e-5, atol=1e-30)
    # The plume itself is untouched by the sensor.
    assert np.array_equal(raw.ap.world.plume.xy, lag.ap.world.plume.xy)


def test_noisy_readings_are_seeded_and_leave_the_world_alone():
    sigma = 0.01
    a = Harness(_sensor_scenario(odour_noise=sigma), seed=5)
    b = Harness(_sensor_scenario(odour_noise=sigma), seed=5)
    clean = Harness(_sensor_scenario(), seed=5)
    for h in (a, b, clean):
        h.run(40.0)
    ya, yb, c = (np.array([v for _, v in _odour(h)]) for h in (a, b, clean))
    assert np.array_equal(ya, yb)
    assert np.all(ya >= 0)
    # Where the plume is strong clipping never bites: there the error is N(0, sigma).
    strong = c > 5 * sigma
    assert strong.sum() > 100
    d = (ya - c)[strong]
    assert d.std() == pytest.approx(sigma, rel=0.15)
    assert abs(d.mean()) < 4 * sigma / math.sqrt(d.size)
    # Wind estimates and plume as without noise: the sensor's generator is its own.
    wind = [[m.get_msgbuf() for _, m in h.messages("WIND_COV")] for h in (a, clean)]
    assert wind[0] == wind[1]
    assert np.array_equal(a.ap.world.plume.xy, clean.ap.world.plume.xy)
    # Another seed: other noise.
    other = Harness(_sensor_scenario(odour_noise=sigma), seed=6)
    other.run(40.0)
    assert not np.array_equal(np.array([v for _, v in _odour(other)]), ya)
