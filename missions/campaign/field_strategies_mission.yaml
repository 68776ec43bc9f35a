# plume-pilot mission missions/campaign/field_strategies_mission.yaml: missions/field.yaml
# (the field mission) with an infotaxis belief grid for the field starts, for the
# missions/campaign/field_strategies*.yaml campaigns; flown with crossing_time it is the
# field mission (tests/test_field_missions.py holds the two equal but for the grid).
# Until this copy was remade from missions/field.yaml it lacked the far leash, the pass's
# zigzag and withdrawal, and the dwell; the 6100 and 10700 figures (README) were flown on
# that older copy. On this one, infotaxis over the whole field grid (training seeds
# 5700-5723, one flight per cell of missions/campaign/field.yaml without the cast, full
# loop only): success r = 2 m 0.42 [0.24, 0.61], arrivals 9/2/3/10, final distance median
# 11.7 m; from the 40 m starts it came no closer than 13-36 m in 6 of 12. Not held out.
# The field mission: the demo mission (missions/demo.yaml; its navigator, line hold and
# arrival rule unchanged) for a start outside the plume, tens of metres downwind, in a
# patchy, meandering plume. Flown by missions/campaign/field.yaml against
# missions/sitl/field.yaml. What it adds:
# - search.sweep: before the first detection, zigzag 30 m across the wind at 1 m/s, each
#   leg 2 m further upwind, instead of hovering until odour drifts by;
# - plume_lost: no detection for 30 s -> the same sweep again from the newest detection,
#   advancing upwind (turning back 4 m past the most upwind detection), or downwind once a
#   reading >= near_level was seen (a meandering
#   plume far downwind swings metres away; a 60 s wide cast then RTL gave up on it; a
#   sweep upwind from where the vehicle was had flown on past the source);
# - arrival.near_level: the leash, the upwind exit and "no odour for lost_s" are in force
#   only once a reading >= 40 (the arrival's young-puff level) was seen.
#   Far downwind the puffs are metres wide and weak (readings of 1-16 at 20-30 m where the
#   threshold is 0.06) and their gaps of clean air are no upwind end: with the rules on
#   from the first detection they pulled the vehicle back downwind (measured: 0/6 within
#   2 m, 30 m downwind, meandering 0.2 m/s, seeds 8810-8815);
# - arrival.far_leash_m: before that, a cast stops drifting upwind 3.5 m past the newest
#   detection (the upwind component cut, no exit counted): weak readings up to the source
#   at TI 0.30 left casts drifting on past it, crossing the source line metres to its side;
# - arrival.confirm_level: a re-entry confirms the edge only if it met a reading >= 40. At
#   TI 0.05 strong puffs reach 10-14 m downwind; the meander's gaps there were re-entered
#   among readings of 1-5 and confirmed as the source's end (training seed 5000: a false
#   arrival 6 m from the source).
# - failsafes.wind_settle_s: hover until the autopilot's wind estimate has been valid 47 s
#   in the air before navigating (the drag-fusion filter's time constant at PX4's default
#   parameters, sim/sitl/CONTRACT.md "Wind estimate"; neither autopilot flags convergence,
#   README "Wind as a real vehicle knows it"). Navigating at once, an ArduPilot start flew
#   its first sweep leg downwind on the first, noisy estimate (training seed 5305).
# - arrival.dwell_s (see the arrival section): arrival also once the upwind edge has
#   stayed put (within 2 m) for 90 s among readings >= 500: near the source the vehicle
#   circled it for minutes with exits that never confirmed (training seeds 5302, 5312).
# - the sensor (one mission for a PID and a MOX sensor): told its rise and decay (the
#   campaign's mission_knows_sensor_lag, or sensor.preset / rise_s / decay_s), the arrival
#   reads the concentration the sensor is in now (the rise inverted as for detection; a MOX
#   sensor's 5 s decay inverted too, over sensor.decay_window_s, default 1 s) and hears of a
#   detection only while that is >= the threshold, so the levels below are concentrations
#   for either sensor and the edge is where odour was met, not where a MOX tail faded
#   (without it: 0 of 48 MOX arrivals declared, held-out seeds 9800-9895).
# No sensor threshold: the campaign fills in the SITL world's (plume.threshold).
name: field
takeoff_altitude_m: 2.0
search_altitude_m: 2.0
strategy:
  navigator:
    strategy: crossing_time
    ground_speed_m_s: 0.5
    # Used when a campaign cell flies infotaxis. The grid lies around the first detection
    # (plume_pilot.infotaxis_model.InfotaxisParams), which the field starts put up to 40 m
    # downwind of the source: 44 m upwind (the 40 m start and two 2 m sweep legs), 2 m
    # downwind, and 12 m to either side (a wind estimate 15 degrees off the plume's axis
    # over 40 m, the 13-14 degrees measured on training seeds 5305/5308, plus a metre);
    # 0.5 m cells and 1 s decisions as the defaults. 92 x 48 cells. Geometry only: the
    # encounter model is the default, fitted to the paper's world at TI 0.15, not refitted.
    infotaxis: {grid_upwind_m: 44.0, grid_downwind_m: 2.0, grid_half_width_m: 12.0, cell_m: 0.5, decision_interval_s: 1.0}
    alpha_min_deg: 30.0
    alpha_max_deg: 120.0
  step_hz: 10.0
  seed: 0
  line_hold_gain_per_s: 1.5
# As missions/demo.yaml (tuned there on campaign seeds 5000-5039, 5100-5199), plus near_level.
arrival:
  odour_level: 40.0
  near_level: 40.0
  # Before they engage, a cast without odour stops drifting upwind 3.5 m (the engaged
  # leash's length) past the newest detection; nothing pulls the vehicle back. Where the
  # readings stay weak to the end (TI 0.30: 1-20 at 5 m from the source) the casts drifted
  # on past the source: of the 14 training flights that missed success at r = 2 m, 5 first
  # crossed the source line 2.2-3.5 m to its side on a cast, 10-28 s after the newest
  # detection, and 4 on a plume-lost sweep begun upwind of the source. Closed loop on
  # training seeds 5300-5371 (field.yaml's 72 cells once, full loop), correct/false/missed/
  # none and success r = 0.5 / 1 / 2 m: without 62/1/8/1, 0.51 / 0.68 / 0.81; with it
  # 62/1/7/2, 0.61 / 0.82 / 0.90 (8 flights gained success at 2 m, 1 lost it). A narrower
  # plume-lost sweep near the source (10 m instead of 30) was tried on the same seeds and
  # gained nothing (0.78 at 2 m, 3 false arrivals): not kept.
  far_leash_m: 3.5
  confirm_level: 40.0
  max_upwind_of_last_detection_m: 3.5
  upwind_exit_m: 2.0
  return_m: 2.0
  min_reentries: 2
  lost_s: 10.0
  confirm_m: 1.0
  edge_offset_m: 0.8
  # The pass ends 3.5 m upwind of the edge (the leash). At TI 0.05 the edge can lie 3-4 m
  # downwind of the source, so the pass turns back short of it; a pass to 5 m (leash 5.0,
  # confirm_pass_m 4.2) was tried on training seeds 5300-5371: 62/1/7/2 -> 64/1/5/2, success
  # r = 2 m 0.90 -> 0.90 (one flight gained, one lost), final distance p90 3.2 -> 4.8 m: not
  # kept.
  confirm_pass_m: 2.7
  # The pass zigzags 2 m either side of the line, and odour met on it more than 1.8 m
  # (edge_offset_m + confirm_m) upwind of the edge the arrival rested on withdraws the
  # declaration. The false arrivals of the training seeds are at TI 0.05, 6-17 m out, where
  # the plume is narrow and the autopilot's wind estimate some 13 degrees off its axis
  # (seeds 5305, 5308: mean measured wind 13-14 degrees from the true one): the vehicle left
  # the plume through its side, and a straight pass along the measured wind missed its
  # continuation. 2 m: twice the 0.9 m a 15-degree error drifts across the wind over the
  # 3.5 m leash. Closed loop on training seeds 5300-5371 (field.yaml's 72 cells once, the
  # full loop; with the dwell below), correct/false/missed/none, success r = 2 m:
  #   before (straight pass, no dwell): 58/3/10/1, 54/72; with both: 62/1/8/1, 58/72
  # (seed 5305 false 16.7 m -> correct 2.3 m, seed 5310 false -> missed; estimate error > 2 m
  # in 12 -> 10 flights).
  confirm_pass_width_m: 2.0
  withdraw_m: 1.8
  goto_tolerance_m: 0.2
  # Also arrive once the upwind edge has moved <= 2 m upwind for 90 s while readings >= 500
  # keep coming (the newest within lost_s). The max-time misses circle the source for
  # minutes among readings of 1,670-16,000 with lost exits, which never confirm, and
  # confirmations cancelled by the edge creeping upwind. 500 is above every false
  # arrival's strongest reading on the training seeds (71-470, TI 0.05, 5-16 m out): with
  # the dwell's level at confirm_level (40) the replay on seeds 5300-5334 and 5600-5623 added
  # false arrivals at every dwell_s tried (45-90 s). Chosen by replaying the rule on the
  # logged tracks of training seeds 5300-5334 (both runs below) and 5600-5623
  # (docs/arrival_replay.py; a replay is exact up to the first point where the variant
  # flies differently): dwell_s 45/60/90 x dwell_m 1/2 x dwell_level 40/500/2000, all 94
  # tracks, correct/false/missed/none base 73/11/10/0; 90/2/500 78/11/5/0, 60/1/2000
  # 78/11/5/0, 90/1/500 77/11/6/0, 60/2/500 77/14/3/0, 45/1/None 69/23/2/0.
  # Replayed on the held-out flights of missions/campaign/field_sensors.yaml (seeds
  # 9800-9895, flown without it; PID flights) it declared 6 of the missed flights, 4 of
  # them with estimates 4.0-8.0 m from the source, and moved 2 correct estimates from
  # 0.3 / 0.8 m to 1.8 / 2.2 m; it was off until re-chosen on training seeds with the
  # estimate's error as a criterion: replayed on training seeds 5300-5371 (flown without
  # it) it declares 3 of the 10 missed flights with estimates 0.3-0.7 m from the source
  # and adds no false arrival (45 s or dwell_level 200 declared earlier and worse: errors
  # 2.6-10.5 m); one correct estimate moves from 0.3 to 2.5 m. On in the closed loop
  # above.
  dwell_s: 90.0
  dwell_m: 2.0
  dwell_level: 500.0
search:
  sweep: {width_m: 30.0, leg_upwind_m: 2.0, speed_m_s: 1.0}
# The plume-lost sweep turns back downwind 4 m upwind of the most upwind detection, and back
# upwind 10 m downwind of the newest (training seeds 5200-5223, expanding cast: unbounded
# 20/0/3/1 correct/false/missed/none, final distance p90 12.1 m; bound 4 m 21/0/2/1, 2.4 m;
# bound 8 m 20/0/3/1, 2.5 m). Unbounded it flew on upwind past a source it had reached
# without a reading >= near_level (held-out seeds 9300-9371: 24 missed arrivals, final 17-29 m).
plume_lost: {after_s: 30.0, action: sweep, sweep_upwind_limit_m: 4.0, sweep_downwind_limit_m: 10.0}
# Starts up to 40 m downwind and 10 m off the plume; the sweep reaches 15 m either side.
max_mission_time_s: 600.0
geofence: {radius_m: 70.0, max_altitude_m: 10.0, action: rtl}
battery: {low_pct: 25.0, action: rtl}
end_action: land
# Training seeds 5300-5334 (missions/campaign/field_train.yaml, the first 35 of its 72
# flights: start 20 m, every other factor; the full loop only), correct/false/missed/none,
# success within 2 m [Wilson 95 %], final distance median / p90:
#   wind_settle_s 0:  27/5/3/0, 0.71 [0.55, 0.84], 0.9 / 7.1 m
#   wind_settle_s 47: 28/3/4/0, 0.69 [0.52, 0.81], 1.2 / 5.8 m
# (TI 0.05: false 5 -> 3 of 12; TI 0.15: missed 0 -> 2 of 12). Not a significant difference
# on 35 flights; kept for the false arrivals it removed and because a wrong early wind is a
# real vehicle's, not the model's. Tried with it, no effect: a re-entry below confirm_level
# leaving the count as it was instead of resetting it (seeds 5300-5319: all 20 identical;
# replayed on seed 5312's track, the count it kept was reset at the next exit anyway, by the
# edge moving). The max-time misses there circle the source for minutes with mostly "lost"
# exits (no odour for lost_s), which never confirm: that, not a level, is what limits them.
# arrival.dwell_s 90 (dwell_m 2, dwell_level 500), closed loop on new training seeds
# 5600-5623 (plume-pilot campaign missions/campaign/field_train.yaml --seed 5600 --flights 24
# --workers 2, a mission copy; start 20 m, TI 0.05 and 0.15, every other factor):
#   without: 18/3/3/0, 0.71 [0.51, 0.85], 0.7 / 8.9 m
#   with:    20/3/1/0, 0.71 [0.51, 0.85], 0.6 / 5.0 m
# (the replay on the baseline's logs predicted 20/3/1/0). Two misses (5600, 5611) declared;
# the false arrivals (all TI 0.05) are untouched: the dwell does not act on them.
failsafes: {wind_settle_s: 47.0}
