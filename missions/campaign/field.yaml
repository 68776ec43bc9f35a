# plume-pilot campaign missions/campaign/field.yaml: the field mission (missions/field.yaml)
# in the field world (missions/sitl/field.yaml): starts 20 or 40 m downwind and 10 m off the
# plume's axis (outside it), turbulence intensity 0.05-0.30, meandering 0 or 0.2 m/s, both
# autopilot flavours, and the navigator's cast (paper, centred, expanding) as a factor:
# 3 x 2 x 2 x 2 x 3 = 72 cells; 216 flights fly each three times. Flight i flies cell
# i mod 72 on world seed seed + i. Every world is also flown by the ideal vehicle and by
# the straight-upwind baseline, both with the same plume-finding sweep.
name: field
description: Field starts outside a patchy, meandering plume; the sweep, the gated near-source rules and the cast variants.
mission: ../field.yaml
scenario: ../sitl/field.yaml
grid:
  start_distance_m: [20, 40]
  turbulence_intensity: [0.05, 0.15, 0.30]
  meander_amplitude_m_s: [0.0, 0.2]
  autopilot: [px4, ardupilot]
  start_crosswind_m: [10]
  cast: [paper, centred, expanding]
  # The world (missions/sitl/field.yaml) flies the multicopter on the autopilot's wind
  # estimate with a PID sensor. Further factors, each doubling the grid:
  # vehicle_model: [multicopter, ideal_lag]
  # wind_source: [estimate, anemometer]
  # odour_sensor: [pid, mox]
  # source_height: [flight, ground]   # not with this world's (the paper's) vertical spread, which
  #   leaves no odour at 2 m from a ground source, nor with one mission for both heights: a
  #   ground source is flown by missions/campaign/field_ground.yaml (surface-layer spread,
  #   the mission descending to 0.5 m), which fails over a source at flight altitude
flights: 216
seed: 9000
sitl: {mode: auto, speed: 10}
# The straight-upwind baseline is also flown through the full loop: the same vehicle, wind
# estimate, sensor, sweep and rules, only the strategy differs.
sitl_baseline: true
# The mission is told its sensor's rise and decay, as a user who knows their sensor configures it.
mission_knows_sensor_lag: true
