# A field mission for plume-pilot fly: every key, with its default reasoning.
# Local NED metres and vehicle-time seconds throughout.
name: example
takeoff_altitude_m: 2.0          # climb here after arming (AUTO.TAKEOFF / GUIDED takeoff)
search_altitude_m: 2.0           # the navigator flies here (odour sensor at source height)
# Optional waypoint (local NED of the autopilot: origin where its estimator came up, at the
# take-off point on PX4, ArduPilot and the bundled SITL) flown to before searching, e.g.
# 10 m north and 5 m west of the take-off point:
# transit: {north_m: 10.0, east_m: -5.0, speed_m_s: 1.0, tolerance_m: 0.5}
transit: null
sensor:                          # the odour sensor's decision: reading -> detection
  # Detection: odour >= this, in the sensor's units. It is THIS sensor's calibrated detection
  # level and must be stated for a real flight. (The bundled SITL world's is
  # m / ((2 pi)^1.5 * 1 m^3) = 0.0635, which the demo fills in by itself.)
  threshold: 0.0635
  stale_s: 1.0                   # older odour -> no detection (warned once)
  min_hits: 1                    # consecutive readings >= threshold for a detection
  lag_s: 0.0                     # the sensor's first-order time constant tau (s): readings are compensated, y + tau dy/dt
  # A sensor that rises and decays at different rates, instead of lag_s (not with it):
  preset: null                   # ideal | pid (tau 0.1 s) | mox (tau rise 1 s, decay 5 s); see sim/sitl/README.md
  rise_s: null                   # tau while the reading rises (overrides the preset's), s
  decay_s: null                  # tau while it decays, s
  # Rising-edge compensation y + rise_s * slope (slope > 0) with the slope over this window, s.
  slope_window_s: 0.25
  # What the arrival reads (the concentration the sensor is in now): a sensor with decay_s
  # >= 2 such windows has its decay inverted too, y + decay_s * slope over this window, s.
  decay_window_s: 1.0
strategy:
  navigator:                     # plume_pilot.navigation.NavigatorParams
    strategy: crossing_time      # or internal_counter (fixed counter-turn legs of counter_s), upwind, infotaxis
    ground_speed_m_s: 0.5
    alpha_min_deg: 30.0          # cast angle to upwind, drawn uniformly in [min, max] per cycle
    alpha_max_deg: 120.0
    counter_s: 1.0               # internal_counter only
    cast: paper                  # legs from t_c: paper (t_c each, alternating) | centred (first t_c/2) | expanding
    cast_growth: 1.2             # expanding only: each leg this factor longer than the last
    count_resolution_s: 0.25     # episodes and legs shorter than this are not counted (summary metrics only)
    min_wind_m_s: 1.0e-6         # below this the upwind direction is undefined: hover
    infotaxis:                   # strategy infotaxis only (plume_pilot.infotaxis; missions/infotaxis.yaml flies it)
      grid_upwind_m: 22.0        # the belief's grid around the first detection, in the wind frame
      grid_downwind_m: 2.0
      grid_half_width_m: 5.0
      cell_m: 0.5                # must divide the grid's extents
      decision_interval_s: 1.0   # a move of ground speed x this, every interval and at every new detection
      zero_visited: false        # also rule out the cell the vehicle stands on (Vergassola's model; README)
      model:                     # Vergassola et al.'s encounter rate, fitted by python -m plume_pilot.infotaxis_fit
        diffusivity_m2_s: 0.00648
        lifetime_s: 79.4
        amplitude_hz: 10.7       # R / ln(lambda / a), hits per second
        sensor_m: 0.1            # a: the rate is taken at distances >= a
  step_hz: 10.0                  # navigator rate (the setpoint stream has its own 25 Hz schedule)
  seed: 0
  line_hold_gain_per_s: 0.0      # surging: steer back onto the line through the newest detection (1/s; 0 off)
  line_hold_max_m_s: 0.5         # at most this fast across the line
arrival:                         # the pilot cannot know the source: no odour lies upwind of it
  odour_level: 2.0               # a reading >= this is a young puff (near the source); needed first
  max_upwind_of_last_detection_m: 2.5  # leash: upwind command cut this far upwind of the newest detection
  return_m: 2.0                  # then return this far downwind of the detections' upwind edge
  return_speed_m_s: 0.5
  seek_s: 20.0                   # nothing there: crosswind zigzag this long, then the navigator again
  lost_s: 10.0                   # no detection this long (after odour_level was met): return as well
  min_reentries: 2               # re-entries whose upwind reach did not move the edge -> arrival
  confirm_m: 1.0                 # reaching further upwind than this beyond the edge moves it
  edge_offset_m: 0.0             # the source is this far upwind of the detections' edge
  upwind_exit_m: null            # no odour for lost_s once this far upwind of the newest detection = left upwind
  confirm_pass_m: null           # once declared: fly this far upwind through the estimate (leash-bounded), then back
  confirm_pass_width_m: null     # ... zigzagging this far either side of the line (null: straight)
  withdraw_m: null               # odour on the pass this far upwind of the edge withdraws the arrival (null: never)
  min_uncertainty_m: 0.3         # floor of the estimate's reported uncertainty
  wind_average_s: 30.0           # "upwind" is along the measured wind averaged over this
  goto_speed_m_s: 0.5            # arrival: fly to the estimate, then the end action there
  goto_tolerance_m: 0.3
  goto_timeout_s: 60.0
  near_level: null               # leash, upwind exit and lost engage once a reading >= this (null: at once)
  near_hold_s: null              # with near_level: ... only this long after the newest such reading (null: for good)
  far_leash_m: null              # before they engage: upwind motion cut this far upwind of the newest detection
  confirm_level: null            # a re-entry confirms the edge only if it met a reading >= this (null: any)
  dwell_s: null                  # also arrive once the edge moved <= dwell_m upwind this long, engaged (null: off)
  dwell_m: 1.0                   # ... with readings >= dwell_level (null: confirm_level, else odour_level)
  dwell_level: null              # ... the newest within lost_s
  max_entropy_bits: null         # infotaxis only: also arrive once the belief's entropy is <= this (bits), at its maximum
  descend_to_m: null             # from the first detection on, fly the search at this altitude, m (null: stay at search_altitude_m)
search:                          # before the first detection
  sweep: null                    # null: hover until odour | {width_m, leg_upwind_m, speed_m_s}: zigzag across
                                 # the wind, width_m wide, each leg leg_upwind_m further upwind
plume_lost:
  after_s: 30.0                  # no detection for this long after the first one
  action: wide_cast              # hold | land | rtl | wide_cast | sweep (search.sweep again, from here)
  wide_cast: {leg_s: 4.0, growth: 1.5, speed_m_s: 0.5, max_s: 60.0, then: rtl}
  # The sweep action's bounds (null: none): back downwind this far upwind of the most upwind
  # detection, back upwind this far downwind of the newest (missions/field.yaml: 4 and 10).
  sweep_upwind_limit_m: null
  sweep_downwind_limit_m: null
max_mission_time_s: 300.0
geofence:                        # cylinder around center_ned_m (null: the take-off point)
  radius_m: 50.0
  center_ned_m: null
  max_altitude_m: 20.0
  margin_m: 1.0                  # setpoints stop the vehicle this far inside
  brake_time_s: 1.0
  action: rtl
battery: {low_pct: 25.0, action: rtl}
failsafes:
  wind_stale_s: 2.0              # older / implausible wind -> hover in place
  wind_settle_s: 0.0             # hover until the wind estimate has been valid this long in the air (0: off)
  position_stale_s: 1.0          # older position (estimator lost it) -> hold, exit 3
  max_wind_m_s: 20.0
  link_timeout_s: 3.0            # no heartbeat this long -> stop commanding
  link_restore_wait_s: 60.0      # then give up (exit 3)
  on_link_restored: resume       # resume | hold | land | rtl | exit
  arm_timeout_s: 20.0
  takeoff_timeout_s: 30.0
  land_timeout_s: 60.0
end_action: land                 # after arrival or max time: land | rtl | hold
