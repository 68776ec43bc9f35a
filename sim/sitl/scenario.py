"""SITL scenario: the world, where the vehicle starts, its limits, its sensors, faults.

Plain frozen dataclasses with validation; ``plume_pilot.sitl_cli`` loads them from YAML with
``plume_common.dataconf`` (sim/ itself never imports plume_pilot). Units in names, sim time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from plume_common.errors import ParameterError
from plume_common.sensor_presets import odour_preset
from sim.config import WorldConfig
from sim.sitl.default_rates import TELEMETRY_RATES

# Longest odour time constant accepted, s (MOX recovery: up to tens of seconds).
_MAX_ODOUR_TAU_S = 60.0


def _finite(
    name: str, v: float, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> None:
    if not (isinstance(v, (int, float)) and math.isfinite(v)):
        raise ParameterError(name, f"must be a finite number, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ParameterError(name, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ParameterError(name, f"must be <= {hi}, got {v}")


@dataclass(frozen=True)
class HomeParams:
    """Geodetic position of the scenario's NED origin, the point ``source_ned_m`` and
    ``vehicle_start_ned_m`` are measured from (not the vehicle's take-off point unless the
    start is [0, 0, 0]): every latitude/longitude the SITL sends or reads is converted
    through it, flat earth."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        _finite("lat_deg", self.lat_deg, -89.9, 89.9)
        _finite("lon_deg", self.lon_deg, -180.0, 180.0)
        _finite("alt_m", self.alt_m, -500.0, 9000.0)


VEHICLE_MODELS = ("multicopter", "ideal_lag")
# Where the autopilot's local NED (LOCAL_POSITION_NED, HOME_POSITION x/y/z, local position
# targets) has its origin: ``home`` = the vehicle's start, where PX4's and ArduPilot's
# estimators set theirs; ``source`` = on the ground below the source (the SITL's old frame).
LOCAL_ORIGINS = ("home", "source")
VEHICLE_TURBULENCE = ("dryden", "white")


@dataclass(frozen=True)
class VehicleParams:
    """Multicopter limits and response; ``model`` names the vehicle model.

    ``ideal_lag`` (``sim.sitl.kinematics``): velocity follows its target with a first-order
    lag ``velocity_tau_s``, acceleration clipped to ``max_accel_m_s2``; the air never pushes
    it. ``multicopter`` (``sim.sitl.multicopter``): a point mass of ``mass_kg`` with thrust up
    to ``thrust_to_weight`` times its weight along a tilting body axis, the flavour's own
    velocity controller (its gains are PARAMs) and drag against the air: rotor momentum drag
    ``rotor_drag_n_s_m`` (N per m/s of airspeed, horizontal) plus bluff-body drag
    1/2 ``air_density_kg_m3`` ``drag_area_m2`` |v|^2. Defaults: a 1.5 kg quadcopter (sources
    in sim/sitl/CONTRACT.md); ``velocity_tau_s`` is not used by it. ``turbulence``: the
    turbulence in the air that pushes it (rms TI U either way): ``dryden`` (first-order
    MIL-F-8785C low-altitude spectra, correlated over seconds) or ``white`` (the plume
    model's per-step draw; ``multicopter.AirAtVehicle``)."""

    model: str = "ideal_lag"
    turbulence: str = "dryden"

    max_speed_m_s: float = 5.0
    max_climb_m_s: float = 2.0
    max_descent_m_s: float = 1.5
    max_accel_m_s2: float = 3.0
    velocity_tau_s: float = 0.3
    # Position hold / position setpoints: v = (p_target - p) / position_tau_s, clipped.
    position_tau_s: float = 1.0
    max_yaw_rate_deg_s: float = 90.0
    takeoff_alt_m: float = 2.5
    takeoff_speed_m_s: float = 1.0
    land_speed_m_s: float = 0.7
    rtl_alt_m: float = 5.0
    # Estimator converging after boot: arming refused before this (sim s).
    prearm_delay_s: float = 1.5
    mass_kg: float = 1.5
    thrust_to_weight: float = 2.0
    rotor_drag_n_s_m: float = 0.225
    drag_area_m2: float = 0.03
    air_density_kg_m3: float = 1.225

    def __post_init__(self) -> None:
        if self.model not in VEHICLE_MODELS:
            raise ParameterError("model", f"must be one of {', '.join(VEHICLE_MODELS)}, got {self.model!r}")
        if self.turbulence not in VEHICLE_TURBULENCE:
            raise ParameterError(
                "turbulence", f"must be one of {', '.join(VEHICLE_TURBULENCE)}, got {self.turbulence!r}"
            )
        # Enough thrust to climb and to tilt; below 1.2 a multicopter cannot hold altitude
        # at any useful tilt.
        _finite("thrust_to_weight", self.thrust_to_weight, 1.2, 10.0)
        _finite("rotor_drag_n_s_m", self.rotor_drag_n_s_m, 0.0, 10.0)
        _finite("drag_area_m2", self.drag_area_m2, 0.0, 2.0)
        _finite("air_density_kg_m3", self.air_density_kg_m3, 0.5, 1.5)
        for name in (
            "max_speed_m_s",
            "max_climb_m_s",
            "max_descent_m_s",
            "max_accel_m_s2",
            "velocity_tau_s",
            "position_tau_s",
            "max_yaw_rate_deg_s",
            "takeoff_alt_m",
            "takeoff_speed_m_s",
            "land_speed_m_s",
            "rtl_alt_m",
            "mass_kg",
        ):
            _finite(name, getattr(self, name), 0.0, lo_open=True)
        _finite("prearm_delay_s", self.prearm_delay_s, 0.0)
        if self.takeoff_speed_m_s > self.max_climb_m_s:
            raise ParameterError("takeoff_speed_m_s", "must not exceed max_climb_m_s")
        if self.land_speed_m_s > self.max_descent_m_s:
            raise ParameterError("land_speed_m_s", "must not exceed max_descent_m_s")


# The wind the autopilot reports on MAVLink (WIND_COV / WIND), see sim.sitl.wind_estimate:
# truth_lowpass = the wind at the vehicle low-passed plus white noise (the original model);
# estimate = the autopilot's own drag-fusion estimate; anemometer = the same estimate on
# MAVLink, the pilot's wind coming from an anemometer on the companion port.
WIND_SOURCES = ("truth_lowpass", "estimate", "anemometer")


@dataclass(frozen=True)
class WindEstimateParams:
    """The autopilot's drag-fusion wind estimate (``wind_source: estimate | anemometer``).

    Modelled as the EKF's two wind states, each a scalar Kalman filter fusing the drag
    specific force at ``fusion_rate_hz`` (sim.sitl.wind_estimate). The defaults are PX4
    EKF2's at its default parameters, derived in ``drag_fusion_defaults()`` (the test
    checks these numbers against it):

    * ``fusion_rate_hz`` 20: EstimatorInterface::setDragData averages at least 5 IMU samples
      of the 100 Hz EKF per drag sample.
    * ``tau_s`` 47.1: steady-state time constant sqrt(R dt / Q) / H with R = EKF2_DRAG_NOISE
      2.5 (m/s^2)^2, dt = 0.05 s, Q = EKF2_WIND_NSD^2 = 0.05^2 (m/s)^2/s, and H = d(drag
      acceleration)/d(wind) = EKF2_MCOEF 0.15 1/s (hovering: the momentum drag dominates; the
      bluff-body term 0.5 rho v^2 / EKF2_BCOEF adds rho |v| / 100 = 0.012 1/s per m/s).
    * ``noise_m_s`` 0.243: the steady-state error of the estimate from the measurement noise
      alone, sqrt(R dt / (2 tau H^2)) per component, correlated over ``tau_s``.
    * ``init_sigma_m_s``: the wind states' uncertainty when they start. None: the flavour's,
      PX4 1.0 m/s (initial_wind_uncertainty, Ekf::resetWindCov), ArduPilot 20 m/s
      (WIND_VEL_VARIANCE_MAX = 400 in setWindMagStateLearningMode: the first drag samples
      move the estimate almost all the way, so it starts noisy and settles).
    """

    tau_s: float = 47.1
    noise_m_s: float = 0.243
    fusion_rate_hz: float = 20.0
    init_sigma_m_s: float | None = None

    def __post_init__(self) -> None:
        _finite("tau_s", self.tau_s, 0.0, 3600.0, lo_open=True)
        _finite("noise_m_s", self.noise_m_s, 0.0, 10.0)
        _finite("fusion_rate_hz", self.fusion_rate_hz, 0.0, 400.0, lo_open=True)
        if self.tau_s * self.fusion_rate_hz < 1.0:
            raise ParameterError("tau_s", "must be at least one fusion period")
        if self.init_sigma_m_s is not None:
            _finite("init_sigma_m_s", self.init_sigma_m_s, 0.0, 1000.0, lo_open=True)


@dataclass(frozen=True)
class AnemometerParams:
    """An anemometer on a mast above the props, read by the companion computer and served by
    ``plume-pilot sitl --anemometer udp:HOST:PORT`` (sim.sitl.anemometer). Each reading is the
    wind at the vehicle (as the plume sees it) in local NED, where the air blows TO, with
    white noise ``noise_m_s`` per component: the sonic anemometer's own error plus what is left
    of the vehicle's motion and the rotor wash after the companion's correction (FT205/Gill
    WindSonic data sheets: +-0.1-0.3 m/s below 10 m/s)."""

    rate_hz: float = 10.0
    noise_m_s: float = 0.2
    # A failed anemometer: no readings from this sim time on (None: never).
    silent_after_s: float | None = None

    def __post_init__(self) -> None:
        _finite("rate_hz", self.rate_hz, 0.0, 100.0, lo_open=True)
        _finite("noise_m_s", self.noise_m_s, 0.0, 10.0)
        if self.silent_after_s is not None:
            _finite("silent_after_s", self.silent_after_s, 0.0)


@dataclass(frozen=True)
class SensorParams:
    """Sensor streams. ``wind_source`` picks what WIND_COV / WIND carry (``WIND_SOURCES``);
    ``truth_lowpass`` (the default) is a low-pass (``wind_smoothing_tau_s``) of the wind at
    the vehicle plus white noise of ``wind_noise_m_s`` per component and sample;
    ``estimate`` / ``anemometer`` the autopilot's drag-fusion estimate (``wind_estimate``).

    The odour sensor's response (``sim.sitl.sensor``): a first-order response whose time
    constant is ``odour_rise_s`` while the concentration exceeds the output and
    ``odour_decay_s`` while it is below, and additive Gaussian noise of standard deviation
    ``odour_noise`` in the reading's units, readings clipped at 0. ``odour_preset`` (ideal,
    pid, mox: ``plume_common.sensor_presets.ODOUR_PRESETS``) gives all three; each explicit key
    overrides the preset's. ``odour_lag_s`` is the symmetric sensor (rise = decay = lag) and
    cannot be given with rise or decay. The defaults (preset ideal) report the plume's
    concentration exactly."""

    odour_rate_hz: float = 20.0
    wind_rate_hz: float = 5.0
    wind_noise_m_s: float = 0.05
    wind_smoothing_tau_s: float = 1.0
    wind_source: str = "truth_lowpass"
    wind_estimate: WindEstimateParams = field(default_factory=WindEstimateParams)
    anemometer: AnemometerParams = field(default_factory=AnemometerParams)
    # Odour sensor height above the vehicle's reference point, m (0: at the vehicle).
    odour_height_offset_m: float = 0.0
    odour_preset: str = "ideal"
    # None: the preset's. Time constants tau, s (63 % of a step; t90 = tau ln 10).
    odour_lag_s: float | None = None
    odour_rise_s: float | None = None
    odour_decay_s: float | None = None
    # Noise standard deviation in the reading's units (None: the preset's, a fraction of the
    # world's detection threshold).
    odour_noise: float | None = None

    def __post_init__(self) -> None:
        try:
            odour_preset(self.odour_preset)
        except ValueError as e:
            raise ParameterError("odour_preset", str(e)) from None
        for name in ("odour_lag_s", "odour_rise_s", "odour_decay_s"):
            if getattr(self, name) is not None:
                _finite(name, getattr(self, name), 0.0, _MAX_ODOUR_TAU_S)
        if self.odour_lag_s is not None and (self.odour_rise_s is not None or self.odour_decay_s is not None):
            raise ParameterError(
                "odour_lag_s",
                "give either odour_lag_s (rise = decay = lag) or odour_rise_s/odour_decay_s, not both",
            )
        rise, decay = self.odour_time_constants()
        if (rise > 0) != (decay > 0):
            raise ParameterError(
                "odour_rise_s" if rise == 0 else "odour_decay_s",
                f"rise and decay must both be > 0 or both 0 (rise {rise} s, decay {decay} s with "
                f"preset {self.odour_preset})",
            )
        if self.odour_noise is not None:
            _finite("odour_noise", self.odour_noise, 0.0)
        _finite("odour_rate_hz", self.odour_rate_hz, 0.0, 200.0, lo_open=True)
        _finite("wind_rate_hz", self.wind_rate_hz, 0.0, 100.0, lo_open=True)
        _finite("wind_noise_m_s", self.wind_noise_m_s, 0.0)
        _finite("wind_smoothing_tau_s", self.wind_smoothing_tau_s, 0.0)
        _finite("odour_height_offset_m", self.odour_height_offset_m, -10.0, 10.0)
        if self.wind_source not in WIND_SOURCES:
            raise ParameterError(
                "wind_source", f"must be one of {', '.join(WIND_SOURCES)}, got {self.wind_source!r}"
            )

    def odour_time_constants(self) -> tuple[float, float]:
        """(rise, decay) time constants, s: the explicit keys, else the preset's."""
        pre = odour_preset(self.odour_preset)
        if self.odour_lag_s is not None:
            return float(self.odour_lag_s), float(self.odour_lag_s)
        rise = pre.rise_s if self.odour_rise_s is None else float(self.odour_rise_s)
        decay = pre.decay_s if self.odour_decay_s is None else float(self.odour_decay_s)
        return rise, decay

    def odour_noise_abs(self, threshold: float) -> float:
        """The noise standard deviation in the reading's units, for a world whose detection
        threshold is ``threshold`` (the preset's is a fraction of it)."""
        if self.odour_noise is not None:
            return float(self.odour_noise)
        return odour_preset(self.odour_preset).noise_per_threshold * float(threshold)


@dataclass(frozen=True)
class BatteryParams:
    start_pct: float = 100.0
    # Drain while armed, % per sim second.
    drain_pct_per_s: float = 0.05
    low_pct: float = 20.0
    # At or below this the vehicle lands (failsafe "battery_critical").
    critical_pct: float = 5.0
    voltage_full_v: float = 16.8
    voltage_empty_v: float = 13.2

    def __post_init__(self) -> None:
        _finite("start_pct", self.start_pct, 0.0, 100.0)
        _finite("drain_pct_per_s", self.drain_pct_per_s, 0.0)
        _finite("low_pct", self.low_pct, 0.0, 100.0)
        _finite("critical_pct", self.critical_pct, 0.0, 100.0)
        if self.critical_pct > self.low_pct:
            raise ParameterError("critical_pct", "must not exceed low_pct")
        _finite("voltage_full_v", self.voltage_full_v, 0.0, lo_open=True)
        _finite("voltage_empty_v", self.voltage_empty_v, 0.0, lo_open=True)


@dataclass(frozen=True)
class LinkDrop:
    """Drop all traffic both ways during [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        _finite("start_s", self.start_s, 0.0)
        _finite("duration_s", self.duration_s, 0.0, lo_open=True)


@dataclass(frozen=True)
class ModeTakeover:
    """At ``at_s`` the mode is switched as if the RC pilot took over."""

    at_s: float
    mode: str = "LOITER"

    def __post_init__(self) -> None:
        _finite("at_s", self.at_s, 0.0)
        if self.mode not in ("POSCTL", "LOITER", "ALTCTL", "BRAKE", "LAND", "RTL"):
            raise ParameterError(
                "mode", f"must be POSCTL, LOITER, ALTCTL, BRAKE, LAND or RTL, got {self.mode!r}"
            )


@dataclass(frozen=True)
class FaultParams:
    odour_silent_after_s: float | None = None
    wind_silent_after_s: float | None = None
    link_drop: LinkDrop | None = None
    refuse_offboard: bool = False
    deny_arming: bool = False
    mode_takeover: ModeTakeover | None = None

    def __post_init__(self) -> None:
        for name in ("odour_silent_after_s", "wind_silent_after_s"):
            v = getattr(self, name)
            if v is not None:
                _finite(name, v, 0.0)


@dataclass(frozen=True)
class Scenario:
    """One SITL world. ``wind_from_deg``: compass direction the mean wind comes FROM.
    ``source_ned_m``: source in the scenario's NED (origin at ``home``'s latitude/longitude),
    [north, east] or [north, east, down]; its height is ``world.plume.source_height_m``
    (>= 0), and a down given must be -source_height_m. ``vehicle_start_ned_m`` is in the same
    frame, as are the truth file's ``ned_m``. ``local_origin`` (``LOCAL_ORIGINS``) places the
    autopilot's own local NED, what MAVLink carries: see ``local_origin_ned_m``."""

    world: WorldConfig = field(default_factory=WorldConfig)
    wind_from_deg: float = 270.0
    source_ned_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    home: HomeParams = field(default_factory=HomeParams)
    vehicle_start_ned_m: list[float] = field(default_factory=lambda: [20.0, 0.0, 0.0])
    vehicle_start_yaw_deg: float = 0.0
    local_origin: str = "home"
    # Default stream rates: "sitl" (the SITL's table) or "flavour" (sim.sitl.default_rates).
    telemetry_rates: str = "sitl"
    radii_m: list[float] = field(default_factory=lambda: [0.5, 1.0])
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    faults: FaultParams = field(default_factory=FaultParams)
    # Physics / timer step of the autopilot, sim s (the plume steps at world.dt_s).
    step_s: float = 0.01
    truth_rate_hz: float = 4.0
    # Gust schedule horizon of the wind model, sim s.
    duration_hint_s: float = 1800.0

    def __post_init__(self) -> None:
        _finite("wind_from_deg", self.wind_from_deg, -360.0, 360.0)
        if len(self.source_ned_m) not in (2, 3):
            raise ParameterError("source_ned_m", "must be [north, east] or [north, east, down]")
        for i, v in enumerate(self.source_ned_m):
            _finite(f"source_ned_m[{i}]", v)
        if len(self.source_ned_m) == 3:
            d = float(self.source_ned_m[2])
            h = self.world.plume.source_height_m
            if d > 0:
                raise ParameterError("source_ned_m", f"down must be <= 0: a source below ground, got {d}")
            if abs(d + h) > 1e-9:
                raise ParameterError(
                    "source_ned_m",
                    f"down must be -world.plume.source_height_m ({-h}), got {d}: the source's height "
                    "is the plume's (give [north, east] to take it from there)",
                )
        if len(self.vehicle_start_ned_m) != 3:
            raise ParameterError("vehicle_start_ned_m", "must be [north, east, down]")
        for i, v in enumerate(self.vehicle_start_ned_m):
            _finite(f"vehicle_start_ned_m[{i}]", v)
        if self.vehicle_start_ned_m[2] != 0:
            raise ParameterError("vehicle_start_ned_m", "down must be 0: the vehicle starts on the ground")
        _finite("vehicle_start_yaw_deg", self.vehicle_start_yaw_deg, -360.0, 360.0)
        if self.local_origin not in LOCAL_ORIGINS:
            raise ParameterError(
                "local_origin", f"must be one of {', '.join(LOCAL_ORIGINS)}, got {self.local_origin!r}"
            )
        if self.telemetry_rates not in TELEMETRY_RATES:
            raise ParameterError(
                "telemetry_rates",
                f"must be one of {', '.join(TELEMETRY_RATES)}, got {self.telemetry_rates!r}",
            )
        if not self.radii_m:
            raise ParameterError("radii_m", "need at least one radius")
        for i, r in enumerate(self.radii_m):
            _finite(f"radii_m[{i}]", r, 0.0, lo_open=True)
        _finite("step_s", self.step_s, 0.001, 0.05)
        if self.step_s > self.world.dt_s + 1e-12:
            raise ParameterError("step_s", f"must not exceed world.dt_s ({self.world.dt_s})")
        _finite("truth_rate_hz", self.truth_rate_hz, 0.0, 100.0, lo_open=True)
        _finite("duration_hint_s", self.duration_hint_s, 0.0, lo_open=True)

    @property
    def local_origin_ned_m(self) -> tuple[float, float, float]:
        """The autopilot's local NED origin in the scenario's NED: a local position is the
        scenario position minus this. ``home``: the vehicle's start on the ground (PX4 EKF2
        and ArduPilot EKF3 set their origin at the first good GPS fix, where the vehicle
        stands; sim/sitl/CONTRACT.md, "Local frame"); ``source``: the ground below the
        source."""
        ne = self.vehicle_start_ned_m if self.local_origin == "home" else self.source_ned_m
        return (float(ne[0]), float(ne[1]), 0.0)
