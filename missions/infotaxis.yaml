# The demo mission (missions/demo.yaml) with the infotaxis navigator (Vergassola et al.
# 2007, plume_pilot.infotaxis): everything else -- sensor, line hold, arrival, plume lost,
# geofence, failsafes -- is the demo's. Fly it in the demo world:
#   plume-pilot demo --mission missions/infotaxis.yaml --seed S
# The source estimate is the belief's maximum (summary.json source_estimate.how says so);
# the demo's upwind-edge rule decides when arrival is declared, and the vehicle flies to
# the estimate. arrival.max_entropy_bits (off here, see below) would also declare it.
name: infotaxis
takeoff_altitude_m: 2.0
search_altitude_m: 2.0
# No sensor threshold: the demo fills in the SITL world's (plume.threshold).
strategy:
  navigator:
    strategy: infotaxis
    ground_speed_m_s: 0.5
    # The belief's grid (22 m upwind of the first detection, 2 m downwind, +-5 m across,
    # 0.5 m cells: it holds the demo world's source from the 15 m start), decision every
    # 1 s (a 0.5 m move, one cell) and the encounter model fitted to the default world
    # (plume_pilot.infotaxis_model): the navigator's defaults, not tuned on flights.
    infotaxis: {grid_upwind_m: 22.0, grid_downwind_m: 2.0, grid_half_width_m: 5.0, cell_m: 0.5, decision_interval_s: 1.0}
  step_hz: 10.0
  seed: 0
  # The autopilot's velocity lag carries the vehicle on across the plume after a crossing;
  # near the source the plume is a +-0.1 m line: hold the surges on the line through the
  # newest detection.
  line_hold_gain_per_s: 1.5
# Arrival: upwind of the source there is no odour. Never more than 3.5 m upwind of the
# newest detection; on leaving the plume upwind (the leash, or no odour for 10 s once 2 m
# upwind of it), return 2 m downwind of the detections' upwind edge and re-enter; 2
# re-entries that do not move the edge upwind (and a reading >= 40, a young puff) declare
# arrival; the vehicle flies to the estimate and lands there.
# Tuned on full-loop lockstep SITL flights, training seeds 5000-5039
# (plume-pilot campaign missions/campaign/demo.yaml --seed 5000 --flights 40); reported
# on held-out seeds (--seed 7000 --flights 100, and the demo's seeds 0-19).
arrival:
  odour_level: 40.0
  max_upwind_of_last_detection_m: 3.5
  upwind_exit_m: 2.0
  return_m: 2.0
  min_reentries: 2
  lost_s: 10.0
  confirm_m: 1.0
  # The last puffs are met downwind of the source: the mean edge of the training flights
  # (the offset moves the estimate only, not the search) lay 0.81 m downwind of it
  # (median 0.50; TI 0.05: 2.2).
  edge_offset_m: 0.8
  # Once declared: a pass straight upwind through the estimate, 2.7 m beyond it (the leash:
  # 3.5 m upwind of the edge), then back to it; odour met on the pass moves the edge and
  # the pass on with it. The autopilot's velocity lag makes the last detections stop 1-3 m
  # short of the source at TI 0.05; the pass, flown as a straight line, finds what the
  # navigator's casts missed there. Chosen (2.7 m over 1.5 m) on training seeds
  # 5000-5039 and 5100-5199.
  confirm_pass_m: 2.7
  goto_tolerance_m: 0.2
  # The entropy arrival rule (arrive once the belief's entropy is <= this, at its maximum)
  # is off: on training seeds 5000-5007 (plume-pilot campaign, this mission, strategy
  # infotaxis, lockstep PX4) it declared arrival metres short of the source -- 2 bits: 1
  # correct, 7 false; 1 bit: 3 correct, 5 false; off: 6 correct, 0 false, 2 missed. The
  # fitted encounter model's plume is narrow (lambda = 0.013 m), so a few hits make the
  # belief sharp far from the source.
  max_entropy_bits: null
plume_lost: {after_s: 50.0, action: wide_cast}
max_mission_time_s: 400.0
geofence: {radius_m: 40.0, max_altitude_m: 10.0, action: rtl}
battery: {low_pct: 25.0, action: rtl}
end_action: land
