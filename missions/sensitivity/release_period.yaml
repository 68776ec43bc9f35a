# Sensitivity, not calibration: the release period T at a fixed emission rate q = m / T
# (plume.emission_rate_per_s). The default T = 1 s (sim/plume.py says why); shorter periods
# merge the puffs into a continuous ribbon. T = 0.05 s keeps ~20x more puffs alive.
name: release_period
description: Release period T 0.05-1 s at fixed emission rate, TI 0.05, 0.15, 0.30.
sweep:
  plume.release_period_s: [0.05, 0.1, 0.25, 0.5, 1.0]
  wind.turbulence_intensity: [0.05, 0.15, 0.30]
n_fields: 10
fliers_per_field: 100
radii_m: [0.15, 0.20, 0.25]
start: {x_min_m: 6.0, x_max_m: 20.0}
time_limit_s: 300.0
seed: 2018
