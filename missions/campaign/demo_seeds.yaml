# plume-pilot campaign missions/campaign/demo_seeds.yaml: the flights of
# `plume-pilot demo --seed S` for S = 0..19 (the demo mission in the demo world, TI 0.15,
# PX4, lockstep), as a campaign so they run W at a time and are judged by the truth.
name: demo_seeds
description: The demo's own flights, seeds 0-19, with the ideal vehicle and straight-upwind twins.
mission: ../demo.yaml
scenario: ../sitl/demo.yaml
grid:
  autopilot: [px4]
flights: 20
seed: 0
sitl: {mode: lockstep}
ideal: true
