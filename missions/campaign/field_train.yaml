# plume-pilot campaign missions/campaign/field_train.yaml --workers 2: the field grid
# (missions/campaign/field.yaml) on training seeds from 5300, the full loop only (no ideal
# vehicle, no baseline), for choosing the field mission's free parameters; held-out seeds
# are 9500+ (and 9800+). Override the mission with a copy to compare a variant.
name: field_train
description: Field grid, full loop only, training seeds for the field mission's parameters.
mission: ../field.yaml
scenario: ../sitl/field.yaml
grid:
  start_distance_m: [20, 40]
  turbulence_intensity: [0.05, 0.15, 0.30]
  meander_amplitude_m_s: [0.0, 0.2]
  autopilot: [px4, ardupilot]
  start_crosswind_m: [10]
  cast: [paper, centred, expanding]
flights: 72
seed: 5300
sitl: {mode: auto, speed: 10}
ideal: false
sitl_baseline: false
mission_knows_sensor_lag: true
