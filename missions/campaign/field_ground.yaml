# plume-pilot campaign missions/campaign/field_ground.yaml: a source on the ground. The
# ground-source field mission (missions/field_ground.yaml: missions/field.yaml plus
# arrival.descend_to_m 0.5) in the ground-source field world (missions/sitl/field_ground.yaml:
# reflecting ground, the surface layer's vertical spread), from the field campaign's starts
# (20 or 40 m downwind, 10 m off the axis), TI 0.15 and 0.30, meandering 0 or 0.2 m/s, PX4:
# 2 x 2 x 2 = 8 cells; flight i flies cell i mod 8 on world seed seed + i.
# Every world is also flown by the ideal vehicle and by straight upwind through the full loop.
# Training seeds 5500-5531 (32 flights, full loop only): 28 correct / 0 false / 4 missed /
# 0 none, success within 2 m 0.88 [0.72, 0.95], final distance median 0.6 m; sim/sitl/README.md,
# "A source on the ground", has the straight-upwind and no-descent comparisons.
# Held out, seeds 10200-10247 (this file; docs/field_ground_campaign_10200.md): 43/2/3/0,
# success r=2 m 0.88 [0.75, 0.94] against straight upwind (SITL) 0.62, paired +0.25
# [+0.10, +0.40]; final distance median 0.6 m. Again on seeds 12200-12247 at 724899d
# (--seed 12200; docs/field_ground_campaign_12200.md): 43/0/5/0, 0.88 [0.75, 0.94] against
# 0.65, paired +0.23 [+0.06, +0.40]; final distance median 0.6 m.
name: field_ground
description: A source on the ground, the vehicle descending to 0.5 m once it has found the plume.
mission: ../field_ground.yaml
scenario: ../sitl/field_ground.yaml
grid:
  start_distance_m: [20, 40]
  turbulence_intensity: [0.15, 0.30]
  meander_amplitude_m_s: [0.0, 0.2]
  autopilot: [px4]
  start_crosswind_m: [10]
flights: 48
seed: 10200
sitl: {mode: auto, speed: 10}
ideal: true
sitl_baseline: true
mission_knows_sensor_lag: true
