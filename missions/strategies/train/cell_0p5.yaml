# Training (seed 1, held out: 2018): infotaxis's belief cell, chosen by the project's rule for a
# strategy's free parameter (best worst-case gain over the twins at R = 0.15 m over TI
# 0.05/0.15/0.30; cast_growth was chosen so). 0.5 m (worst -0.31) beat 0.25 m (worst -0.40).
name: train_cell_0p5
description: infotaxis belief cell 0.5 m on training seed 1 (TI 0.05, 0.15, 0.30)
sweep:
  wind.turbulence_intensity: [0.05, 0.15, 0.30]
fixed:
  navigator.strategy: infotaxis
  navigator.infotaxis: {cell_m: 0.5}
n_fields: 2
fliers_per_field: 50
fields_per_batch: 2
radii_m: [0.15, 0.20, 0.25]
start: {x_min_m: 6.0, x_max_m: 20.0}
time_limit_s: 300.0
seed: 1
