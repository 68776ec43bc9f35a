# plume-pilot campaign missions/campaign/field_strategies_paired_infotaxis.yaml --seed S: the worlds of
# missions/campaign/field_strategies.yaml (starts 20 m downwind and 10 m off the axis, TI 0.15,
# no meander, both autopilots) all flown by infotaxis. With its twin file
# (field_strategies_paired_{crossing_time,infotaxis}.yaml) on the same --seed, flight i of both
# is the same world (seed S + i, PX4 on even i, ArduPilot on odd i), so the two strategies are
# paired world by world. The straight-upwind and ideal-vehicle flights are left to
# field_strategies.yaml (flown on the same seeds there).
name: field_strategies_paired_infotaxis
description: The field_strategies worlds, every one flown by infotaxis (paired with the twin file on the same seeds).
mission: field_strategies_mission.yaml
scenario: ../sitl/field.yaml
grid:
  strategy: [infotaxis]
  autopilot: [px4, ardupilot]
  start_distance_m: [20]
  start_crosswind_m: [10]
  turbulence_intensity: [0.15]
  meander_amplitude_m_s: [0.0]
flights: 16
seed: 10700
sitl: {mode: auto, speed: 10}
ideal: false
sitl_baseline: false
mission_knows_sensor_lag: true
