# As missions/strategies/infotaxis.yaml with starts 2x the paper's distance (12-40 m instead of
# 6-20 m; the paper's cross-wind rule, the group's own measured virtual plume). Infotaxis's
# belief reaches 42 m upwind of the first detection: the farthest start plus the default's
# 2 m (its 22 m for the paper's 20 m); nothing else changes.
name: far_infotaxis
description: Strategy infotaxis vs TI from 12-40 m downwind, beside its straight-upwind twins (small comparison).
sweep:
  wind.turbulence_intensity: [0.05, 0.15, 0.30]
fixed:
  navigator.strategy: infotaxis
  navigator.infotaxis: {grid_upwind_m: 42.0}
n_fields: 4
fliers_per_field: 50
fields_per_batch: 4
radii_m: [0.15, 0.20, 0.25]
start: {x_min_m: 12.0, x_max_m: 40.0}
time_limit_s: 300.0
seed: 2018
