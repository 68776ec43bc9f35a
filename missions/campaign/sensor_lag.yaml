# plume-pilot campaign missions/campaign/sensor_lag.yaml: what the odour sensor's response
# time costs. The demo mission in the demo world (TI 0.15) with a first-order sensor lag
# of 0-2 s (MOX/PID sensors: 0.1-2 s, sensors.odour_lag_s) on both autopilot flavours; the
# summary's "by odour_lag_s" table gives success and arrival accuracy against it. The
# mission is told the time constant (mission_knows_sensor_lag: its sensor.lag_s), so the
# detector compensates the lag, as for a sensor whose response time is known. The ideal
# vehicle reads the concentration itself, so its column is the no-lag reference per world.
name: sensor_lag
description: Full-loop SITL flights of the demo mission against the odour sensor's time constant.
mission: ../demo.yaml
scenario: ../sitl/demo.yaml
grid:
  odour_lag_s: [0.0, 0.5, 1.0, 2.0]
  autopilot: [px4, ardupilot]
mission_knows_sensor_lag: true
flights: 16
seed: 2000
sitl: {mode: auto, speed: 10}
