# Liberzon et al. (2018), Figs. 4-6 and Table 1: success vs turbulence intensity.
# Everything not swept is the shared parameter set (sim.config.WorldConfig and
# NavigatorParams defaults: U = 1 m/s, ground speed 0.3 m/s, alpha 30-120 deg, dt 0.05 s).
name: ti_sweep
description: Turbulence intensity 0.05-0.30; 10 fields x 100 fliers per level (paper, Figs. 4-6, Table 1).
sweep:
  wind.turbulence_intensity: [0.05, 0.10, 0.15, 0.20, 0.25, 0.30]
n_fields: 10
fliers_per_field: 100
radii_m: [0.15, 0.20, 0.25]
# Paper: 6-20 m downstream, +-0.4-1 m transversely. We use the widest, +-1 m, for every
# file: it holds the plume at every TI and meander amplitude swept, fliers outside the
# plume never start and are excluded anyway, and one region keeps the files comparable.
start: {x_min_m: 6.0, x_max_m: 20.0, y_half_width_m: 1.0}
# The paper sets no flight-time limit; 300 s is > 4x its mean flight time (Table 1).
time_limit_s: 300.0
seed: 2018
