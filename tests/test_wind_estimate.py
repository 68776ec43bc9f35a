"""The autopilot's own wind estimate (sensors.wind_source: estimate) and the SITL's anemometer:
defaults derived from PX4's parameters, no wind before the wind states start, the lag and the
noise of the filter as parameterised, and the validation of the new keys."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from sitl_util import Harness, scenario

from plume_common.dataconf import ConfigError
from plume_pilot.campaign.spec import load_campaign
from sim.config import WorldConfig
from sim.plume import PlumeParams
from sim.sitl import SensorParams
from sim.sitl.anemometer import AnemometerPort
from sim.sitl.process import ROOT
from sim.sitl.scenario import AnemometerParams, WindEstimateParams
from sim.sitl.wind_estimate import DragFusionWind, drag_fusion_defaults
from sim.wind import WindParams


def _world(**wind) -> WorldConfig:
    return WorldConfig(wind=WindParams(**wind), plume=PlumeParams(source_height_m=2.0))


def _estimate_scenario(est: WindEstimateParams | None = None, **wind):
    sens = SensorParams(wind_source="estimate", wind_estimate=est or WindEstimateParams())
    return scenario(world=_world(**wind), sensors=sens, duration_hint_s=400.0)


def test_defaults_are_px4_ekf2_steady_state():
    tau, noise = drag_fusion_defaults()
    d = WindEstimateParams()
    assert d.tau_s == pytest.approx(tau, abs=0.05) and d.noise_m_s == pytest.approx(noise, abs=5e-4)
    assert d.fusion_rate_hz == pytest.approx(1.0 / 0.05)
    # More drag noise: slower; more process noise: faster (the PX4 parameter descriptions).
    assert drag_fusion_defaults(drag_noise_m2_s4=5.0)[0] > tau > drag_fusion_defaults(wind_nsd=0.1)[0]


def _t_air(h: Harness) -> float:
    return min(s["t_s"] for s in h.truth if s.get("type") == "state" and s["in_air"])


def test_px4_sends_no_wind_cov_until_the_wind_states_start_in_the_air():
    h = Harness(_estimate_scenario(mean_speed_m_s=2.0, turbulence_intensity=0.01), "px4", seed=4)
    h.run(3.0)  # on the ground, booted: EKF2 does not estimate wind, WIND_COV is not sent
    assert not h.messages("WIND_COV")
    h.arm_and_takeoff(alt_m=2.0)
    msgs = h.messages("WIND_COV")
    assert msgs and min(t for t, _ in msgs) >= _t_air(h) - 0.3  # state records come at 4 Hz
    h.run(30.0)
    var = [m.var_horiz for _, m in h.messages("WIND_COV")]
    # Starts at the reset uncertainty (2 x 1 m/s squared), shrinks as drag is fused.
    assert var[0] == pytest.approx(2.0, rel=0.05) and var[-1] < 0.5 * var[0]
    assert all(b <= a + 1e-6 for a, b in zip(var, var[1:], strict=False))


def test_ardupilot_sends_zero_wind_until_the_wind_states_start_in_the_air():
    h = Harness(_estimate_scenario(mean_speed_m_s=2.0, turbulence_intensity=0.01), "ardupilot", seed=4)
    boot = h.ap.scenario.vehicle.prearm_delay_s
    h.run(3.0)
    ground = h.messages("WIND")
    assert ground and min(t for t, _ in ground) >= boot  # once the EKF aids
    assert all(m.speed == 0.0 and m.direction == 180.0 for _, m in ground)
    h.arm_and_takeoff(alt_m=2.0)
    h.run(20.0)
    air = [m for t, m in h.messages("WIND") if t > _t_air(h) + 1.0]
    assert air and all(m.speed > 0.0 for m in air)


def test_truth_lowpass_stays_the_default_and_is_always_available():
    h = Harness(scenario(world=_world(mean_speed_m_s=2.0)), "px4")
    h.run(1.0)
    assert h.ap.scenario.sensors.wind_source == "truth_lowpass" and h.messages("WIND_COV")


def _settled_filter(tau_s: float, noise_m_s: float, seed: int = 0) -> DragFusionWind:
    f = DragFusionWind(
        WindEstimateParams(tau_s=tau_s, noise_m_s=noise_m_s), "px4", np.random.default_rng(seed)
    )
    return f


def test_step_response_reaches_63_percent_at_the_time_constant():
    tau = 6.0
    f = _settled_filter(tau, 1e-4)
    t_us, step_us = 0, f.period_us
    while t_us < 30 * tau * 1e6:  # the gain settles to its steady state
        f.step(t_us, True, (0.0, 0.0))
        t_us += step_us
    t0 = t_us
    trace = []
    while t_us < t0 + 3 * tau * 1e6:
        f.step(t_us, True, (1.0, -2.0))
        trace.append(((t_us - t0) * 1e-6, f.w_ne[0], f.w_ne[1]))
        t_us += step_us
    t63 = next(t for t, n, _ in trace if n >= 1 - math.exp(-1))
    assert t63 == pytest.approx(tau, abs=2 * step_us * 1e-6)
    t63e = next(t for t, _, e in trace if e <= -2 * (1 - math.exp(-1)))
    assert t63e == pytest.approx(t63, abs=1.5 * step_us * 1e-6)


def test_noise_of_the_settled_estimate_is_noise_m_s():
    tau, noise = 2.0, 0.3
    f = _settled_filter(tau, noise, seed=11)
    t_us, out = 0, []
    while t_us < 4000e6:
        f.step(t_us, True, (1.5, 0.5))
        if t_us > 20 * tau * 1e6:
            out.append(tuple(f.w_ne))
        t_us += f.period_us
    err = np.array(out) - (1.5, 0.5)
    # ~1000 independent stretches of tau: the std is known to a few per cent.
    assert np.abs(err.mean(axis=0)).max() < 0.03
    assert err.std(axis=0) == pytest.approx([noise, noise], rel=0.1)
    # Correlated over tau, as the filter's output is (not white per sample).
    lag = int(round(tau * 20))
    r = np.corrcoef(err[:-lag, 0], err[lag:, 0])[0, 1]
    assert r == pytest.approx(math.exp(-1), abs=0.1)


def test_ardupilot_starts_from_its_first_drag_samples_px4_from_its_reset():
    px4 = DragFusionWind(WindEstimateParams(), "px4", np.random.default_rng(1))
    apm = DragFusionWind(WindEstimateParams(), "ardupilot", np.random.default_rng(1))
    for f in (px4, apm):
        f.step(0, True, (2.0, 0.0))
    # PX4: P = 1 m/s^2 against r ~ 110 (m/s)^2: the first sample moves it ~1 %; ArduPilot's
    # 400 m/s^2 variance (20 m/s sigma) lets it move ~80 % of the way (noisy).
    assert abs(px4.w_ne[0]) < 0.3 and px4.variance_m2_s2 < 1.0
    assert apm.variance_m2_s2 > 10 * px4.variance_m2_s2


def test_fusion_stops_on_the_ground_and_ardupilot_resets_its_covariance_on_restart():
    for flavour, reset in (("px4", False), ("ardupilot", True)):
        f = DragFusionWind(WindEstimateParams(), flavour, np.random.default_rng(0))
        for k in range(100):
            f.step(k * 50_000, True, (1.0, 0.0))
        p_air, w_air = f.variance_m2_s2, list(f.w_ne)
        f.step(5_050_000, False, (3.0, 0.0))
        assert f.started and not f.fusing and f.w_ne == w_air  # frozen on the ground
        f.step(6_000_000, True, (1.0, 0.0))
        assert (f.variance_m2_s2 > p_air) is reset


def test_anemometer_reads_the_wind_at_the_vehicle_with_its_noise():
    sens = SensorParams(anemometer=AnemometerParams(noise_m_s=0.25))
    h = Harness(scenario(world=_world(mean_speed_m_s=2.0, turbulence_intensity=0.1), sensors=sens), seed=2)
    port = AnemometerPort(h.ap, "127.0.0.1", 9)  # only reading() is used: nothing is sent
    try:
        err = []
        for _ in range(3000):
            h.ap.step()
            truth = h.ap.wind.at_vehicle_ne()
            r = port.reading()
            err.append((r["north_m_s"] - truth[0], r["east_m_s"] - truth[1]))
            assert r["t_s"] == pytest.approx(h.ap.t_s)
        err = np.array(err)
        assert err.std(axis=0) == pytest.approx([0.25, 0.25], rel=0.08)
        assert np.abs(err.mean(axis=0)).max() < 0.02
    finally:
        port.close()


@pytest.mark.parametrize(
    "yaml_text,key",
    [
        ("sensors: {wind_source: estimate, wind_estimate: {tau_s: -3}}\n", "sensors.wind_estimate.tau_s"),
        ("sensors: {wind_source: pitot}\n", "sensors.wind_source"),
        ("sensors: {anemometer: {noise_m_s: -0.1}}\n", "sensors.anemometer.noise_m_s"),
        ("sensors: {anemometer: {rate_hz: 0}}\n", "sensors.anemometer.rate_hz"),
    ],
)
def test_bad_wind_keys_exit_2_naming_file_and_key(tmp_path, yaml_text, key):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml_text)
    r = subprocess.run(
        [sys.executable, "-m", "plume_pilot.cli", "sitl", "--scenario", str(p), "--duration", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert key in r.stderr and str(p) in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "url", ["udp:127.0.0.1", "udp:127.0.0.1:99999", "tcp:1.2.3.4:5", "serial:/dev/ttyUSB0"]
)
def test_bad_anemometer_url_exits_2(url):
    r = subprocess.run(
        [sys.executable, "-m", "plume_pilot.cli", "sitl", "--anemometer", url, "--duration", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2 and "--anemometer" in r.stderr and "Traceback" not in r.stderr


def test_campaign_grid_wind_source_is_validated_and_applied(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("grid: {wind_source: [estimate, anemometer]}\nflights: 2\n")
    c = load_campaign(p)
    assert [f.scenario.sensors.wind_source for f in c.flights()] == ["estimate", "anemometer"]
    p.write_text("grid: {wind_source: [estimate, lidar]}\n")
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert "grid.wind_source[1]" in str(e.value) and str(p) in str(e.value)


def test_estimate_draws_from_its_own_stream_only():
    """The estimate's noise comes from its own generator: the plume is the same whichever wind
    source the autopilot reports, and the wind the vehicle feels does not depend on how noisy
    the estimate is (truth_lowpass draws its noise from the vehicle's turbulence stream, as
    it always has, so only the plume is compared with it)."""
    a = Harness(_estimate_scenario(mean_speed_m_s=2.0, turbulence_intensity=0.1), seed=9)
    quiet = WindEstimateParams(noise_m_s=0.01)
    b = Harness(_estimate_scenario(quiet, mean_speed_m_s=2.0, turbulence_intensity=0.1), seed=9)
    c = Harness(dataclasses.replace(a.ap.scenario, sensors=SensorParams()), seed=9)
    for h in (a, b, c):
        h.arm_and_takeoff(alt_m=2.0)
        h.run(10.0)
    assert np.array_equal(a.ap.world.plume.xy, c.ap.world.plume.xy)
    assert a.ap.wind.at_vehicle_ne() == b.ap.wind.at_vehicle_ne()
    assert a.ap.wind.sample_ne() != b.ap.wind.sample_ne()


def test_in_the_sitl_a_gust_is_63_percent_learnt_after_tau_s():
    """The whole SITL: hovering, a wind step (a held gust of the wind model) shows in WIND_COV
    as the first-order response of ``tau_s``."""
    tau = 4.0
    world = _world(
        mean_speed_m_s=1.0,
        turbulence_intensity=0.001,
        gust_amplitude=0.8,
        gust_count=1,
        gust_hold_min_s=40.0,
        gust_hold_max_s=40.0,
    )
    est = WindEstimateParams(tau_s=tau, noise_m_s=0.005)
    sc = scenario(
        world=world, sensors=SensorParams(wind_source="estimate", wind_estimate=est), duration_hint_s=200.0
    )
    h = Harness(sc, "px4", seed=9)
    t_g = float(h.ap.world.wind.gust_start_s[0, 0])
    amp = float(h.ap.world.wind.gust_amplitude_m_s[0, 0])
    h.arm_and_takeoff(alt_m=2.0)
    assert abs(amp) > 0.3 and t_g > h.ap.t_s + 8 * tau  # settled before the step
    h.run(t_g + 2 * tau - h.ap.t_s)
    speed = {t: math.hypot(m.wind_x, m.wind_y) for t, m in h.messages("WIND_COV")}
    before = max(t for t in speed if t < t_g)
    assert speed[before] == pytest.approx(1.0, abs=0.02)
    t_probe = min(t for t in speed if t >= t_g + tau)
    expected = 1.0 + amp * (1 - math.exp(-(t_probe - t_g) / tau))
    assert speed[t_probe] == pytest.approx(expected, abs=0.03)
