# Paper, "Sudden change scenario (racing)" (CARLA): the race car follows an opponent of the
# same size on the default circuit's main straight. Both start at the speed the ego's own
# speed reference (Plan A) allows at s ~ 100 m, 48 m/s (power-limited), the
# opponent 25 m ahead on the line the racing line takes where it brakes (e = -2 m); the ego's reference accelerates
# along the straight, so it closes in and follows. At t = 2 s the opponent brakes at full
# force, about mu g = 1.4 x 9.81 m/s^2, to a standstill. The ego's own braking among
# opponents (cautious_brake_limit 0.5, ~6.5 m/s^2) is weaker than that: it must brake and
# swerve (the straight is 12 m wide).
name: sudden-braking
description: race car follows an opponent that brakes at mu g at t = 2 s (Plan A)
track: null            # DEFAULT_TRACK (dart-gp)
vehicle: race-car
# controller, compensation, compute_delay, actuation_delay: the defaults of every
# scenario (plan-a, full, paper, 0.03 s: the paper's setting; dartmpc.sim.scenario)
laps: 1
seed: 0
t_max: 10.0
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null
measurement_noise: null
process_noise: null
start: {s: 100.0, e: null, v: 48.0}   # on the racing line, at Plan A's reference speed there
controller_config: {}
opponents:
  - name: opponent
    kind: vehicle
    s: 125.0
    e: -2.0            # where the racing line runs when it brakes (s ~ 230-270 m)
    v: 55.0
    length: 4.6
    width: 2.0
    events: [{t: 2.0, accel: 13.7, v: 0.0}]
goal: {past: opponent, distance: 20.0}     # past the stopped opponent and 20 m on
