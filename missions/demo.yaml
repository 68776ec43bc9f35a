# The demo mission flown by `plume-pilot demo` against the SITL scenario missions/sitl/demo.yaml.
name: demo
takeoff_altitude_m: 2.0
search_altitude_m: 2.0
strategy:
  name: crossing_time
  ground_speed_m_s: 0.5
  alpha_min_deg: 30.0
  alpha_max_deg: 120.0
  odour_threshold: 0.0635
  step_hz: 10.0
  seed: 0
arrival: {odour_level: 40.0, window_s: 30.0, min_hits: 2, quiet_s: 25.0}
plume_lost: {after_s: 40.0, action: wide_cast}
max_mission_time_s: 400.0
geofence: {radius_m: 40.0, max_altitude_m: 10.0, action: rtl}
battery: {low_pct: 25.0, action: rtl}
end_action: land
