# plume-pilot campaign missions/campaign/strategies.yaml: the demo mission in the demo world
# flown by the moth's crossing-time strategy and by infotaxis on the same worlds (flight i
# flies cell i mod 2 on world seed seed + i; give an even --flights so both cells see as
# many flights). missions/infotaxis.yaml is the demo mission with the infotaxis navigator,
# so its crossing_time cell is the demo mission (the entropy arrival rule dropped).
name: strategies
description: The demo mission flown by crossing_time and by infotaxis on the same worlds, with the ideal vehicle and straight-upwind twins.
mission: ../infotaxis.yaml
scenario: ../sitl/demo.yaml
grid:
  strategy: [crossing_time, infotaxis]
flights: 20
seed: 1000
sitl: {mode: lockstep}
ideal: true
