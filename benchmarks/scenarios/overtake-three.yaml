# Three slower cars in the corner of `overtake-turn` (dart-gp, s ~ 1450-1650 m), for
# benchmarks/bench_cycle.py: Plan A's cycle with three opponents in range (prediction,
# planner, region and collision rows for each). A train on the centre line at 17 m/s, 35 m
# apart; the ego starts as in overtake-turn (45 m/s, 70 m behind the first).
name: overtake-three
description: race car passes three slower cars in a corner (Plan A, three opponents)
track: null            # DEFAULT_TRACK (dart-gp)
vehicle: race-car
controller: plan-a
compensation: full
compute_delay: paper
actuation_delay: 0.03
laps: 1
seed: 0
t_max: 14.0
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null
measurement_noise: null
process_noise: null
start: {s: 1400.0, e: null, v: 45.0}
controller_config: {}
opponents:
  - {name: slow-car-1, kind: vehicle, s: 1470.0, e: 0.0, v: 17.0, length: 4.6, width: 2.0}
  - {name: slow-car-2, kind: vehicle, s: 1505.0, e: 0.0, v: 17.0, length: 4.6, width: 2.0}
  - {name: slow-car-3, kind: vehicle, s: 1540.0, e: 0.0, v: 17.0, length: 4.6, width: 2.0}
