"""The SITL's multicopter model (sim.sitl.multicopter, sim.sitl.poscontrol): step responses
against what the gains predict, wind pushing it, the integrator rejecting wind, tilt and
thrust limits, its PARAMs, the scenario and campaign keys, ideal_lag kept as it was."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from sitl_util import Harness, scenario, write_scenario

from plume_common.dataconf import ConfigError
from plume_pilot.bundled_sitl import load_scenario
from sim.sitl import VehicleParams
from sim.sitl.kinematics import Kinematics, KinematicState
from sim.sitl.multicopter import AirAtVehicle, Multicopter, dryden_length_scales_m
from sim.sitl.outputs import SimClock
from sim.sitl.params import MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_REAL32, build_params
from sim.sitl.streams import Stream, stream
from sim.sitl.vehicle_step import rise_overshoot, step_response, step_scenario
from sim.sitl.world import World

G = 9.80665
LN9 = math.log(9.0)


def _linear_px4_rise_s(p: float, i: float, d: float, tau: float) -> float:
    """10-90 % rise of PX4's horizontal velocity loop linearised: a_cmd = P e + I int(e) - D a
    (vel_dot = a), tilt (hence a) following a_cmd with a first-order lag tau, no drag."""
    dt = 1e-4
    v = z = a = 0.0
    t = 0.0
    t10 = t90 = None
    while t90 is None and t < 20:
        e = 1.0 - v
        a_cmd = p * e + i * z - d * a
        a += (a_cmd - a) * dt / tau
        v += a * dt
        z += e * dt
        t += dt
        if t10 is None and v >= 0.1:
            t10 = t
        if v >= 0.9:
            t90 = t
    return t90 - t10


def test_px4_step_rise_time_matches_its_gains_and_settles():
    sc = step_scenario(1.0, 0.0)
    r = step_response("px4", sc, still_air=True, duration_s=8.0)
    rise, over = rise_overshoot(r["t_s"], r["vn"], 1.0)
    # MPC_XY_VEL_P_ACC 1.8, _I_ACC 0.4, _D_ACC 0.2, attitude tau = 1/MC_ROLL_P = 1/6.5 s.
    pred = _linear_px4_rise_s(1.8, 0.4, 0.2, 1.0 / 6.5)
    # The first-order bound without I nor attitude lag: ln 9 (1 + D) / P.
    assert 0.5 < pred < LN9 * 1.2 / 1.8 + LN9 / 6.5
    assert 0.8 * pred <= rise <= 1.25 * pred
    assert over < 0.1
    assert abs(r["vn"][-1] - 1.0) < 0.02 and abs(r["ve"][-1]) < 0.01 and abs(r["vd"][-1]) < 0.01


def test_ardupilot_step_rise_time_matches_its_shaping_and_settles():
    sc = step_scenario(1.0, 0.0)
    r = step_response("ardupilot", sc, still_air=True, duration_s=8.0)
    rise, over = rise_overshoot(r["t_s"], r["vn"], 1.0)
    # input_vel_accel_xy shapes the command with shape_vel_accel_xy: a first-order approach of
    # gain PSC_JERK_XY / WPNAV_ACCEL (5 / 3 per s here) with a jerk-limited start; the
    # position and velocity loops make the vehicle follow the shaped velocity closely.
    accel = sc.vehicle.max_accel_m_s2
    shaped_rise = LN9 * accel / 5.0
    assert 0.6 * shaped_rise <= rise <= 1.3 * shaped_rise
    assert over < 0.1
    assert abs(r["vn"][-1] - 1.0) < 0.02 and abs(r["ve"][-1]) < 0.01


def test_uncontrolled_vehicle_drifts_with_the_air():
    """Level, hover thrust, no velocity control: drag relative to the air accelerates it
    towards the wind's velocity (here from the west, 2 m/s, i.e. blowing east)."""
    sc = step_scenario(2.0, 0.01)
    r = step_response("px4", sc, settle_s=0.01, duration_s=40.0, controlling=False)
    ve = r["ve"][-200:].mean()
    assert ve == pytest.approx(2.0, rel=0.05)
    assert abs(r["vn"][-200:].mean()) < 0.1
    # Time constant of the approach: m / (k_rotor + rho CdA |v_rel|) at the start, > 5 s.
    i63 = int(np.argmax(r["ve"] >= 0.63 * 2.0))
    assert r["t_s"][i63] > 5.0


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_integrator_removes_the_steady_ground_velocity_error_in_wind(flavour):
    sc = step_scenario(3.0, 0.02)
    r = step_response(flavour, sc, step_ne_m_s=(0.0, 0.0), settle_s=0.01, duration_s=60.0)
    tail = slice(-1000, None)
    assert abs(r["ve"][tail].mean()) < 0.03 and abs(r["vn"][tail].mean()) < 0.03
    # It leans into the wind: tilt = atan(drag / weight) for airspeed 3 m/s.
    v = sc.vehicle
    drag = v.rotor_drag_n_s_m * 3.0 + 0.5 * v.air_density_kg_m3 * v.drag_area_m2 * 9.0
    tilt = math.atan(drag / (v.mass_kg * G))
    assert r["tilt_rad"][tail].mean() == pytest.approx(tilt, rel=0.15)


def test_without_its_integrator_px4_keeps_a_steady_error_in_wind():
    sc = step_scenario(3.0, 0.02)
    r = step_response(
        "px4", sc, step_ne_m_s=(0.0, 0.0), settle_s=0.01, duration_s=40.0,
        param_overrides={"MPC_XY_VEL_I_ACC": 0.0},
    )  # fmt: skip
    # Steady state: P e = drag / m at airspeed (3 - e); e solves it, about 0.3 m/s.
    assert r["ve"][-500:].mean() > 0.15


@pytest.mark.parametrize(
    "flavour,overrides,limit_deg",
    [
        ("px4", {"MPC_TILTMAX_AIR": 20.0}, 20.0),
        ("ardupilot", {"ANGLE_MAX": 1500.0}, 15.0),
        ("ardupilot", {"ANGLE_MAX": 3000.0, "PSC_ANGLE_MAX": 12.0}, 12.0),
    ],
)
def test_tilt_never_exceeds_the_limit(flavour, overrides, limit_deg):
    sc = step_scenario(2.0, 0.3)
    r = step_response(flavour, sc, step_ne_m_s=(5.0, -5.0), duration_s=8.0, param_overrides=overrides)
    tilt = np.degrees(r["tilt_rad"])
    assert tilt.max() <= limit_deg + 1e-6
    assert tilt.max() > limit_deg - 0.5  # the 7 m/s demand saturates it


def test_px4_thrust_saturates_at_mpc_thr_max():
    sc = step_scenario(1.0, 0.0)
    r = step_response(
        "px4", sc, still_air=True, duration_s=3.0, param_overrides={"MPC_THR_MAX": 0.6},
        command=lambda t: (0.0, 0.0, -2.0),
    )  # fmt: skip
    t_max = sc.vehicle.thrust_to_weight * sc.vehicle.mass_kg * G
    assert r["thrust_n"].max() <= 0.6 * t_max + 1e-9
    assert r["thrust_n"].max() > 0.6 * t_max - 0.01
    # Climb acceleration bounded by the saturated thrust.
    acc = np.diff(-r["vd"]) / sc.step_s
    assert acc.max() <= 0.6 * t_max / sc.vehicle.mass_kg - G + 0.05


def test_ardupilot_throttle_saturates_at_full_thrust():
    sc = step_scenario(1.0, 0.0)
    sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, thrust_to_weight=1.3))
    # Climb shaped at 5 m/s^2 (WPNAV_ACCEL_Z at its maximum) needs 1.5 times the weight.
    r = step_response(
        "ardupilot", sc, still_air=True, duration_s=3.0, command=lambda t: (0.0, 0.0, -2.0),
        param_overrides={"WPNAV_ACCEL_Z": 500.0, "PSC_JERK_Z": 50.0},
    )  # fmt: skip
    t_max = 1.3 * sc.vehicle.mass_kg * G
    assert r["thrust_n"].max() <= t_max + 1e-9
    assert r["thrust_n"].max() > t_max - 0.01


def _mc(**kw) -> object:
    return scenario(vehicle=VehicleParams(model="multicopter", **kw))


def _read(h: Harness, name: bytes):
    k = len(h.rx)
    h.send(h.cli.param_request_read_encode(1, 1, name, -1))
    (v,) = [m for _, m in h.rx[k:] if m.get_type() == "PARAM_VALUE"]
    return v


def _set(h: Harness, name: bytes, value: float, ptype: int = MAV_PARAM_TYPE_REAL32):
    k = len(h.rx)
    h.send(h.cli.param_set_encode(1, 1, name, value, ptype))
    (v,) = [m for _, m in h.rx[k:] if m.get_type() == "PARAM_VALUE"]
    return v


def test_px4_controller_params_read_and_set_with_types_and_ranges():
    h = Harness(_mc(), "px4")
    for name, default in [
        (b"MPC_XY_VEL_P_ACC", 1.8), (b"MPC_XY_VEL_I_ACC", 0.4), (b"MPC_XY_VEL_D_ACC", 0.2),
        (b"MPC_Z_VEL_P_ACC", 4.0), (b"MPC_Z_VEL_I_ACC", 2.0), (b"MPC_Z_VEL_D_ACC", 0.0),
        (b"MPC_TILTMAX_AIR", 45.0), (b"MPC_THR_HOVER", 0.5), (b"MPC_THR_MIN", 0.12),
        (b"MPC_THR_MAX", 1.0), (b"MPC_ACC_HOR_MAX", 5.0), (b"MC_ROLL_P", 6.5),
    ]:  # fmt: skip
        v = _read(h, name)
        assert v.param_value == pytest.approx(default) and v.param_type == MAV_PARAM_TYPE_REAL32
    assert _set(h, b"MPC_XY_VEL_P_ACC", 2.5).param_value == pytest.approx(2.5)
    assert h.ap.params["MPC_XY_VEL_P_ACC"] == pytest.approx(2.5)
    assert _set(h, b"MPC_XY_VEL_P_ACC", 10.0).param_value == pytest.approx(2.5)  # > 5: refused
    assert _set(h, b"MPC_TILTMAX_AIR", 10.0).param_value == pytest.approx(45.0)  # < 20
    assert h.ap.counters.get("rx_param_rejected") == 2


def test_ardupilot_controller_params_read_and_set_with_types_and_ranges():
    h = Harness(_mc(), "ardupilot")
    v = _read(h, b"ANGLE_MAX")
    assert v.param_type == MAV_PARAM_TYPE_INT16 and v.param_value == 3000.0
    assert _read(h, b"PSC_VELXY_P").param_value == pytest.approx(2.0)
    assert _read(h, b"PSC_ACCZ_I").param_value == pytest.approx(1.0)
    assert _set(h, b"ANGLE_MAX", 2500.4, MAV_PARAM_TYPE_INT16).param_value == 2500.0  # C cast
    assert _set(h, b"ANGLE_MAX", 9000.0, MAV_PARAM_TYPE_INT16).param_value == 2500.0  # > 8000
    assert _set(h, b"PSC_VELXY_P", 3.0).param_value == pytest.approx(3.0)
    assert _set(h, b"PSC_VELXY_I", 2.0).param_value == pytest.approx(1.0)  # > 1: refused


def test_ideal_lag_is_the_default_and_has_no_controller_params():
    assert VehicleParams().model == "ideal_lag"
    h = Harness(scenario(), "px4")
    assert type(h.ap.kinematics) is Kinematics
    assert "MPC_XY_VEL_P_ACC" not in h.ap.params
    assert type(Harness(_mc(), "ardupilot").ap.kinematics) is Multicopter


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_multicopter_takes_off_flies_offboard_in_wind_and_lands(flavour):
    h = Harness(_mc(), flavour)
    h.arm_and_takeoff(2.0)
    assert h.events("liftoff")
    h.start_offboard((0.0, 0.0, 0.0))
    h.run(15.0)
    # Holding zero velocity in the scenario's 1 m/s wind: it stays near where it was.
    assert math.hypot(h.ap.vel[0], h.ap.vel[1]) < 0.3
    assert h.ap.vehicle.tilt_rad > 0.0
    h.stream = (1.0, 0.0, 0.0)
    h.run(8.0)
    assert h.ap.vel[0] == pytest.approx(1.0, abs=0.2)


@pytest.mark.parametrize(
    "text,key",
    [
        ("vehicle: {model: quad}\n", "model"),
        ("vehicle: {model: multicopter, thrust_to_weight: 0.9}\n", "thrust_to_weight"),
        ("vehicle: {rotor_drag_n_s_m: -1}\n", "rotor_drag_n_s_m"),
        ("vehicle: {drag_area_m2: .nan}\n", "drag_area_m2"),
        ("vehicle: {air_density_kg_m3: 3}\n", "air_density_kg_m3"),
    ],
)
def test_bad_vehicle_keys_name_key_and_reason(tmp_path, text, key):
    p = write_scenario(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert key in str(e.value) and str(p) in str(e.value)


def test_campaign_grid_vehicle_model_validated(tmp_path):
    from plume_pilot.campaign.spec import load_campaign

    base = "mission: demo.yaml\nscenario: sitl/demo.yaml\nflights: 2\n"
    good = tmp_path / "good.yaml"
    good.write_text(base + "grid: {vehicle_model: [multicopter, ideal_lag]}\n")
    c = load_campaign(good)
    assert [f.scenario.vehicle.model for f in c.flights()] == ["multicopter", "ideal_lag"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(base + "grid: {vehicle_model: [multicopter, hexa]}\n")
    with pytest.raises(ConfigError) as e:
        load_campaign(bad)
    assert "grid.vehicle_model[1]" in str(e.value) and "hexa" in str(e.value)


def test_bench_vehicle_step_writes_the_figure_and_table(tmp_path, capsys):
    from plume_pilot.cli import main

    out = tmp_path / "step.png"
    assert main(["bench", "--vehicle-step", str(out)]) == 0
    assert out.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert text.count("| px4 |") == 2 and text.count("| ardupilot |") == 2


# --- Turbulence at the vehicle (multicopter.AirAtVehicle) ---------------------------------


def _turb_scenario(ti: float, step_s: float = 0.01, turbulence: str = "dryden", wind_m_s: float = 1.0):
    sc = step_scenario(wind_m_s, ti)
    return dataclasses.replace(
        sc, step_s=step_s, vehicle=dataclasses.replace(sc.vehicle, turbulence=turbulence)
    )


def _hover_state(height_m: float = 2.0) -> KinematicState:
    st = KinematicState(pos=[0.0, 0.0, -height_m], yaw_rad=0.0, home_ned=(0.0, 0.0, 0.0), on_ground=False)
    st.armed = True
    return st


def _world(sc, seed: int = 0) -> World:
    w_ss, s_ss = np.random.SeedSequence(seed).spawn(2)
    return World(sc, np.random.default_rng(w_ss), np.random.default_rng(s_ss))


def _air_rng(seed: int) -> np.random.Generator:
    return stream(seed, Stream.VEHICLE_AIR)


def _ou_series(sc, duration_s: float, seed: int = 0) -> tuple[np.ndarray, AirAtVehicle]:
    """Along-wind and crosswind turbulence felt by a vehicle hovering at 2 m (no plume
    stepping: without gusts and meander the mean wind is constant)."""
    clock = SimClock()
    air = AirAtVehicle(sc, _world(sc, seed), clock, _air_rng(seed), _hover_state())
    dt_us = int(round(sc.step_s * 1e6))
    n = int(round(duration_s / sc.step_s))
    out = np.empty((n, 2))
    for k in range(n):
        clock.t_us += dt_us
        air.now()
        out[k] = air.turb_uv
    return out, air


def _acf(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def _bartlett_se(a: float, lag: int, n: int) -> float:
    """Standard error of the sample autocorrelation at ``lag`` of an AR(1) of coefficient a
    (Bartlett's formula)."""
    a2, a2k = a * a, a ** (2 * lag)
    return math.sqrt(((1 + a2) * (1 - a2k) / (1 - a2) - 2 * lag * a2k) / n)


def test_dryden_length_scales_follow_the_low_altitude_model_clamped_at_10_ft():
    # L_u = h / (0.177 + 0.000823 h)^1.2 ft at h = 10 ft: 75.64 ft = 23.05 m; L_v = L_u / 2.
    for h in (0.0, 1.5, 2.0, 3.0):
        lu, lv = dryden_length_scales_m(h)
        assert lu == pytest.approx(23.05, abs=0.01) and lv == pytest.approx(11.53, abs=0.01)
    # h = 5 m = 16.40 ft: 16.40 / 0.19050^1.2 = 120.0 ft = 36.57 m; growing with height.
    assert dryden_length_scales_m(5.0)[0] == pytest.approx(36.57, abs=0.02)
    assert dryden_length_scales_m(30.0)[0] > dryden_length_scales_m(10.0)[0] > 36.57


def test_dryden_correlation_time_is_length_over_the_speed_through_the_air():
    sc = _turb_scenario(0.15)
    st = _hover_state()
    air = AirAtVehicle(sc, _world(sc), SimClock(), _air_rng(0), st)
    lu, lv = dryden_length_scales_m(2.0)
    # Hovering in 1 m/s: the field passes at the wind speed.
    assert air.correlation_times_s() == pytest.approx((lu, lv))
    # Flying 1 m/s into the wind (from the west: west is -east): twice as fast through it.
    st.vel = [0.0, -1.0, 0.0]
    assert air.correlation_times_s() == pytest.approx((lu / 2, lv / 2))
    # Drifting with the air: the eddies' own time L / sigma, not an infinite one.
    st.vel = [0.0, 1.0, 0.0]
    assert air.correlation_times_s() == pytest.approx((lu / 0.15, lv / 0.15))


@pytest.mark.parametrize("step_s,duration_s", [(0.05, 20000.0), (0.01, 4000.0)])
def test_dryden_rms_and_correlation_time_match_the_parameters_at_any_step(step_s, duration_s):
    """Hovering at 2 m in 1 m/s, TI 0.15: rms 0.15 m/s per component, correlation times
    L_u / U = 23.05 s and L_v / U = 11.53 s, at a 50 ms and a 10 ms step alike. Tolerances:
    4 standard errors of each statistic for an AR(1) of the expected parameters."""
    sc = _turb_scenario(0.15, step_s)
    x, air = _ou_series(sc, duration_s)
    n = len(x)
    for col, t_s in enumerate(dryden_length_scales_m(2.0)):
        s = x[:, col]
        a = math.exp(-step_s / t_s)
        # Var of the sample variance of an AR(1): 2 sigma^4 (1 + a^2) / ((1 - a^2) n).
        se_var = math.sqrt(2 * (1 + a * a) / ((1 - a * a) * n))
        assert float(np.mean(s * s)) / 0.15**2 == pytest.approx(1.0, abs=4 * se_var)
        assert abs(s.mean()) < 4 * 0.15 * math.sqrt((1 + a) / ((1 - a) * n))
        # Lag-1 coefficient -> correlation time, and the autocorrelation at one T is 1/e.
        a_hat = _acf(s, 1)
        assert a_hat == pytest.approx(a, abs=4 * math.sqrt((1 - a * a) / n))
        lag = int(round(t_s / step_s))
        assert _acf(s, lag) == pytest.approx(math.exp(-lag * step_s / t_s), abs=4 * _bartlett_se(a, lag, n))
    # Along-wind and crosswind are independent.
    assert abs(float(np.corrcoef(x[:, 0], x[:, 1])[0, 1])) < 4 * math.sqrt(2 * 23.05 / duration_s)
    # The first wind returned is the mean plus the stationary draw, rotated into NED: the
    # plume's x (downwind) is east for wind from the west.
    mn, me = air.world.mean_ne
    assert air.wind_ne == pytest.approx((mn + air.turb_ne[0], me + air.turb_ne[1]))
    assert air.turb_ne == pytest.approx((air.turb_uv[1], air.turb_uv[0]), abs=1e-12)


def test_white_turbulence_is_the_plume_models_draw_bit_for_bit():
    sc = _turb_scenario(0.15, turbulence="white")
    clock = SimClock()
    air = AirAtVehicle(sc, _world(sc), clock, _air_rng(3), _hover_state())
    ref = _air_rng(3)
    mn, me = air.world.mean_ne
    for _ in range(50):
        clock.t_us += 10_000
        u, v = ref.normal(0.0, 0.15, 2)
        dn, de = air.world.frame.vec_to_ned(float(u), float(v))
        assert air.now() == (mn + dn, me + de)


def test_dryden_draws_nothing_when_time_has_not_moved():
    sc = _turb_scenario(0.15)
    clock = SimClock()
    air = AirAtVehicle(sc, _world(sc), clock, _air_rng(0), _hover_state())
    clock.t_us = 10_000
    first = air.now()
    state = air.rng.bit_generator.state
    assert air.now() == first and air.rng.bit_generator.state == state


def _hover_ground_velocity(
    flavour: str, sc, duration_s: float, seed: int = 0, controlling: bool = True, settle_s: float = 60.0
) -> np.ndarray:
    """North and east ground velocity of a vehicle told to hold zero velocity at 2 m, one
    row per step after ``settle_s``. The world is not stepped: without gusts and meander the
    mean wind is constant, and only the air at the vehicle matters here."""
    params = build_params(flavour, sc)
    clock = SimClock()
    st = _hover_state()
    air = AirAtVehicle(sc, _world(sc, seed), clock, _air_rng(seed), st)

    class _Ev:
        def event(self, name: str, **_: object) -> None:
            pass

    mc = Multicopter(st, params, clock, _Ev(), flavour, sc, air.now)  # type: ignore[arg-type]
    mc.controlling = controlling
    dt_us = int(round(sc.step_s * 1e6))
    n_settle = int(round(settle_s / sc.step_s))
    n = int(round(duration_s / sc.step_s))
    out = np.empty((n, 2))
    for k in range(n_settle + n):
        clock.t_us += dt_us
        mc.step(sc.step_s, lambda: (0.0, 0.0, 0.0), lambda: 0.0)
        if k >= n_settle:
            out[k - n_settle] = st.vel[0], st.vel[1]
    return out


def _px4_predicted_rms(sc, t_s: float, c_per_s: float, duration_s: float) -> tuple[float, float]:
    """Ground-velocity rms of PX4's horizontal velocity loop holding zero against a Dryden
    component of rms TI U and correlation time ``t_s``, linearised: v (s + c + C(s)) = c w,
    C(s) = (P + I/s + D s w_f/(s + w_f)) / (tau s + 1) (MPC_XY_VEL_*_ACC, the 5 Hz
    derivative filter MPC_VELD_LP, tilt lag 1/MC_ROLL_P), c the drag's rate linearised at the
    hover airspeed. Returns the rms and the relative standard error of a ``duration_s``
    sample of it (from the predicted spectrum: var(s^2) = 2 pi / D int S^2 d omega)."""
    p = build_params("px4", sc)
    kp, ki, kd = p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
    wf = 2 * math.pi * p["MPC_VELD_LP"]
    tau = 1.0 / p["MC_ROLL_P"]
    sigma = sc.world.wind.fluctuation_rms_m_s
    w = np.logspace(-6, 3, 400_001)
    s = 1j * w
    ctrl = (kp + ki / s + kd * s * wf / (s + wf)) / (tau * s + 1)
    g2 = np.abs(c_per_s / (s + c_per_s + ctrl)) ** 2
    spec = 2 * sigma**2 * t_s / (math.pi * (1 + (w * t_s) ** 2)) * g2  # one-sided, per rad/s
    var = float(np.trapezoid(spec, w))
    var_var = 2 * math.pi / duration_s * float(np.trapezoid(spec * spec, w))
    return math.sqrt(var), 0.5 * math.sqrt(var_var) / var


def test_dryden_turbulence_now_moves_a_hovering_px4_vehicle_as_its_loop_predicts():
    """TI 0.15 in 1 m/s (from the west), holding zero velocity: the ground-velocity rms of
    each component within 30 % (the linearisation) + 4 standard errors of the prediction,
    above what white noise does and far below an uncontrolled vehicle's drift."""
    duration_s = 600.0
    sc = _turb_scenario(0.15)
    v = sc.vehicle
    m, kb = v.mass_kg, 0.5 * v.air_density_kg_m3 * v.drag_area_m2
    # Drag rate linearised at airspeed 1 m/s along east: d(|r| r)/dr = |r| (1 + 1 along).
    c_along = (v.rotor_drag_n_s_m + 2 * kb * 1.0) / m
    c_cross = (v.rotor_drag_n_s_m + kb * 1.0) / m
    lu, lv = dryden_length_scales_m(2.0)
    vel = _hover_ground_velocity("px4", sc, duration_s)
    rms_north, rms_east = (float(np.std(vel[:, i])) for i in range(2))
    for rms, (pred, se) in (
        (rms_east, _px4_predicted_rms(sc, lu / 1.0, c_along, duration_s)),
        (rms_north, _px4_predicted_rms(sc, lv / 1.0, c_cross, duration_s)),
    ):
        assert pred * (0.7 - 4 * se) <= rms <= pred * (1.3 + 4 * se)
    white = _hover_ground_velocity("px4", _turb_scenario(0.15, turbulence="white"), 120.0)
    assert float(np.std(white[:, 1])) < 0.5 * rms_east
    assert float(np.std(white[:, 0])) < 0.5 * rms_north
    # Uncontrolled, it drifts with the air (1 m/s east) and most of its turbulence: through
    # the drag's lag 1/c the rms is sigma sqrt(c T / (1 + c T)), T = L / sigma when drifting,
    # > 0.9 sigma; a 300 s sample of a process this slow keeps at least a third of it.
    drift = _hover_ground_velocity("px4", sc, 300.0, controlling=False, settle_s=60.0)
    assert drift[:, 1].mean() > 0.7
    assert float(np.std(drift[:, 1])) > 3 * rms_east and float(np.std(drift[:, 0])) > 3 * rms_north


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_hovering_velocity_jitter_does_not_depend_on_the_step(flavour):
    """The same air at a 10 ms and a 50 ms step: the vehicle's ground-velocity rms agrees
    within 4 standard errors of their difference (each sample's relative standard error
    from PX4's predicted spectrum above, about 7 % for 600 s)."""
    duration_s = 600.0
    a, b = (
        _hover_ground_velocity(flavour, _turb_scenario(0.15, step_s), duration_s, seed=5)
        for step_s in (0.01, 0.05)
    )
    sc = _turb_scenario(0.15)
    lu, lv = dryden_length_scales_m(2.0)
    se = max(_px4_predicted_rms(sc, t_s, 0.15, duration_s)[1] for t_s in (lu, lv))
    assert 0.04 < se < 0.1
    for i in range(2):
        ra, rb = float(np.std(a[:, i])), float(np.std(b[:, i]))
        assert ra == pytest.approx(rb, rel=4 * math.sqrt(2) * se)


def test_bad_turbulence_key_names_key_and_reason(tmp_path):
    p = write_scenario(tmp_path, "vehicle: {model: multicopter, turbulence: pink}\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert "turbulence" in str(e.value) and "pink" in str(e.value) and str(p) in str(e.value)
    assert "dryden" in str(e.value)
