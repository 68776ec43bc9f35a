# Field world with a source on the ground: missions/sitl/field.yaml with the source at 0 m,
# the ground reflecting the puffs (plume.ground_reflection) and the neutral surface layer's
# vertical spread (plume.vertical_spread: surface_layer, sigma_z = sigma_w t with sigma_w =
# 1.25 u* = 0.52 TI U; sim/vertical.py), without which a ground source leaves no odour at
# flight altitude (sim/sitl/README.md, "A source on the ground").
# Field world: the demo world (wind from the west at 1 m/s, source 2 m above the ground at
# the origin) with the start 30 m downwind and 10 m off the plume's axis, outside the
# plume, and the wind meandering 0.2 m/s over 200 s. missions/campaign/field.yaml varies
# the start, the turbulence and the meandering around it.
# The field vehicle and its sensors: a 1.5 kg multicopter that the air (Dryden turbulence,
# meander) pushes, flown by the flavour's own velocity controller; the wind the pilot gets
# is the autopilot's drag-fusion estimate (WIND_COV / WIND, absent until it starts in the
# air); the odour sensor is a photo-ionisation detector (0.1 s, noise C*/30). Keys:
# sim/sitl/README.md.
world:
  wind:
    mean_speed_m_s: 1.0
    turbulence_intensity: 0.15
    gust_amplitude: 0.0
    meander_amplitude_m_s: 0.2
    meander_period_s: 200.0
  plume:
    source_height_m: 0.0
    spread_coeff: 0.1
    ground_reflection: true
    vertical_spread: surface_layer
  dt_s: 0.05
wind_from_deg: 270
source_ned_m: [0.0, 0.0, 0.0]
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
vehicle_start_ned_m: [10.0, 30.0, 0.0]
vehicle_start_yaw_deg: 270
radii_m: [0.5, 1.0, 2.0]
vehicle:
  model: multicopter
  max_speed_m_s: 3.0
  max_accel_m_s2: 2.0
  velocity_tau_s: 0.3
  takeoff_alt_m: 2.0
sensors: {odour_rate_hz: 20, wind_rate_hz: 5, odour_preset: pid, wind_source: estimate}
battery: {start_pct: 100, drain_pct_per_s: 0.05, low_pct: 20}
