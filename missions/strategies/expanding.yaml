# Strategies on the paper's TI sweep, small: every file in missions/strategies/ has the same
# groups, seed, fields, starts and batching, so group i is the same world, fields and starts
# in each, and every flier flies beside the same straight-upwind twin. Run them together
# (plume-pilot experiment missions/strategies/*.yaml --out DIR): DIR/REPRODUCTION.md then has
# the strategies side by side. 4 fields x 50 fliers per TI (ti_sweep.yaml has 10 x 100);
# seed 2018, held out from every choice of a strategy's parameters.
name: strategies_expanding
description: Strategy expanding vs TI on the paper's starts, beside its straight-upwind twins (small comparison).
sweep:
  wind.turbulence_intensity: [0.05, 0.10, 0.15, 0.20, 0.25, 0.30]
fixed:
  navigator.cast: expanding
n_fields: 4
fliers_per_field: 50
fields_per_batch: 4
radii_m: [0.15, 0.20, 0.25]
start: {x_min_m: 6.0, x_max_m: 20.0}
time_limit_s: 300.0
seed: 2018
