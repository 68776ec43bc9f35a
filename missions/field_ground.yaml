# The field mission for a source known to be on the ground (missions/campaign/field_ground.yaml
# flies it in missions/sitl/field_ground.yaml): missions/field.yaml as it stood, plus
# arrival.descend_to_m: 0.5 — once the plume is found the vehicle tracks it, returns,
# confirms and flies to the estimate at 0.5 m. Over a ground source the odour at height h
# ends about 4-5 h downwind of it (sim/sitl/README.md, "A source on the ground": first
# detections 10 m downwind at 2 m, 2 m downwind at 0.5 m), so the upwind edge read at 2 m
# lies 10 m short of the source. 0.5 m: about two rotor diameters of a 1.5 kg multicopter
# above ground (ground effect small), chosen from that profile, not from flights.
# The rules missions/field.yaml gained since (wind_settle_s, confirm_pass_width_m, withdraw_m,
# the dwell, far_leash_m) are not here: none was flown over a ground source, and far_leash_m
# would cut the approach 3.5 m past the newest detection, where at 2 m the odour ends about
# 10 m short of the source.
#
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
# - arrival.confirm_level: a re-entry confirms the edge only if it met a reading >= 40. At
#   TI 0.05 strong puffs reach 10-14 m downwind; the meander's gaps there were re-entered
#   among readings of 1-5 and confirmed as the source's end (training seed 5000: a false
#   arrival 6 m from the source).
# No sensor threshold: the campaign fills in the SITL world's (plume.threshold).
name: field_ground
takeoff_altitude_m: 2.0
search_altitude_m: 2.0
strategy:
  navigator:
    strategy: crossing_time
    ground_speed_m_s: 0.5
    alpha_min_deg: 30.0
    alpha_max_deg: 120.0
  step_hz: 10.0
  seed: 0
  line_hold_gain_per_s: 1.5
# As missions/field.yaml, except the three levels and descend_to_m. Levels: 40 is a young
# puff in the paper's thin puffs; the surface layer's puffs are metres deep, and at 0.5 m
# over a ground source (TI 0.15; sim/sitl/README.md's profile, C* = 0.0635) the largest
# readings are 6-28 within 2-5 m of the source, 6 at 10 m, 2 at 15 m, <= 1 beyond 20 m;
# at TI 0.30 (peaks TI^-3 lower) about 3.5 at 3 m. 3.0 separates near from far in both,
# chosen from that table, not tuned on flights (training seeds 5500-5515 only evaluate it).
arrival:
  odour_level: 3.0
  near_level: 3.0
  confirm_level: 3.0
  max_upwind_of_last_detection_m: 3.5
  upwind_exit_m: 2.0
  return_m: 2.0
  min_reentries: 2
  lost_s: 10.0
  confirm_m: 1.0
  edge_offset_m: 0.8
  confirm_pass_m: 2.7
  goto_tolerance_m: 0.2
  descend_to_m: 0.5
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
