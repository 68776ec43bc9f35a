# plume-pilot campaign missions/campaign/field_sensors.yaml --workers 2: the field world and
# mission (as missions/campaign/field.yaml) with the wind source and the odour sensor as
# factors: the autopilot's wind estimate or an onboard anemometer (the SITL serves it on a
# companion port, the pilot reads it with --wind), a photo-ionisation detector (0.1 s) or
# a metal-oxide sensor (rise 1 s, decay several seconds; sim/sitl/README.md). The cast is
# the expanding one (missions/field.yaml's sweep bounds were chosen with it on training
# seeds 5200-5223). 2 x 3 x 2 x 2 x 2 x 2 = 96 cells; flight i flies cell i mod 96 on
# world seed seed + i. Every world is also flown by the ideal vehicle and by straight
# upwind through the full loop, with the same sweep.
name: field_sensors
description: Field starts outside the plume; wind estimate vs anemometer, PID vs MOX sensor.
mission: ../field.yaml
scenario: ../sitl/field.yaml
grid:
  start_distance_m: [20, 40]
  turbulence_intensity: [0.05, 0.15, 0.30]
  meander_amplitude_m_s: [0.0, 0.2]
  autopilot: [px4, ardupilot]
  wind_source: [estimate, anemometer]
  odour_sensor: [pid, mox]
  start_crosswind_m: [10]
  cast: [expanding]
flights: 96
seed: 9800
sitl: {mode: auto, speed: 10}
sitl_baseline: true
# The mission is told its sensor's rise and decay, as a user who knows their sensor configures it.
mission_knows_sensor_lag: true
