# Sensitivity, not calibration: Eq. (2)'s increment. The default reads the paper's u', v' as
# new "at every time step" (plume.advection: per_step, Dt = dt = 0.05 s); here the fluctuation
# a puff (and a flier) feels is held for advection_step_s instead (0.05 s = the per-step
# reading again). Centres wander ~sqrt(hold / dt) times more, widening the virtual plume.
name: advection
description: Eq. (2) increment (fluctuation hold 0.05-1 s) at TI 0.05, 0.15, 0.30.
fixed:
  plume.advection: held
sweep:
  plume.advection_step_s: [0.05, 0.25, 1.0]
  wind.turbulence_intensity: [0.05, 0.15, 0.30]
n_fields: 10
fliers_per_field: 100
radii_m: [0.15, 0.20, 0.25]
start: {x_min_m: 6.0, x_max_m: 20.0}
time_limit_s: 300.0
seed: 2018
