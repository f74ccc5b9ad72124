# Paper, "Sudden change scenario (racing)" (CARLA): the race car follows an opponent of the
# same size on the default circuit's main straight; the opponent is a little faster than the
# ego's racing-line profile here (so the ego follows instead of overtaking) and at t = 2 s it
# brakes at full force, about mu g = 1.4 x 9.81 m/s^2, to a standstill. The ego must brake
# and/or swerve.
name: sudden-braking
description: race car behind an opponent that brakes at mu g at t = 2 s (Plan A)
track: null            # DEFAULT_TRACK (dart-gp)
vehicle: race-car
controller: plan-a
compensation: full
compute_delay: paper
actuation_delay: 0.03
laps: 1
seed: 0
t_max: 10.0
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null
measurement_noise: null
process_noise: null
start: {s: 0.0, e: null, v: null}   # on the racing line at its speed (~44 m/s)
controller_config: {}
opponents:
  - name: opponent
    kind: vehicle
    s: 30.0
    e: -3.0            # where the racing line runs here
    v: 52.0
    length: 4.6
    width: 2.0
    events: [{t: 2.0, accel: 13.7, v: 0.0}]
