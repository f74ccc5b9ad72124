# Paper, "Overtaking in a turn scenario (racing)" (CARLA): a slower opponent drives through the
# default circuit's left-hand corner at s ~ 1450-1650 m (R ~ 80 m, racing-line speed ~35 m/s)
# on the centre line at 20 m/s; the ego arrives from the straight on the racing line and has
# to overtake inside the corner, leaving the racing line near the friction limit.
name: overtake-turn
description: race car overtakes a slower opponent inside a corner (Plan A)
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
start: {s: 1300.0, e: null, v: null}   # on the racing line at its speed (braking zone)
controller_config: {}
opponents:
  - {name: slow-car, kind: vehicle, s: 1440.0, e: 0.0, v: 20.0, length: 4.6, width: 2.0}
