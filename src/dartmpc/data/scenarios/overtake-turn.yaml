# Paper, "Overtaking in a turn scenario (racing)" (CARLA): a slower opponent drives through the
# default circuit's left-hand corner at s ~ 1450-1650 m (R ~ 80 m; Plan A's speed reference,
# grip_scale 0.85, ~31 m/s at the apex) on the centre line at 17 m/s, under 60 % of the ego's
# corner speed. The ego starts at the end of the straight before it, 70 m behind the
# opponent, on the racing line at its own reference speed there (45 m/s), brakes into the
# corner and catches the opponent inside it (around s ~ 1540 m): it has to overtake in the
# corner, leaving the racing line, which swings from the outside to the apex across the
# opponent's lane.
name: overtake-turn
description: race car overtakes a slower opponent inside a corner (Plan A)
track: null            # DEFAULT_TRACK (dart-gp)
vehicle: race-car
# controller, compensation, compute_delay, actuation_delay: the defaults of every
# scenario (plan-a, full, paper, 0.03 s: the paper's setting; dartmpc.sim.scenario)
laps: 1
seed: 0
t_max: 12.0
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null
measurement_noise: null
process_noise: null
start: {s: 1400.0, e: null, v: 45.0}   # on the racing line, at Plan A's reference speed there
controller_config: {}
opponents:
  - {name: slow-car, kind: vehicle, s: 1470.0, e: 0.0, v: 17.0, length: 4.6, width: 2.0}
goal: {past: slow-car, distance: 20.0}     # overtaken: 20 m ahead of the slow car
