# One flying lap of the default circuit with the race car.
# The ego starts on the racing line where it crosses the centre-line start (s = 0) at the
# racing line's speed there (a flying start, so lap_time_s is a flying-lap time); the lap
# is timed from that crossing to the next one. Schema: dartmpc.sim.scenario.
name: lap
description: one flying lap of the default circuit (race car, racing line as reference)
track: null            # DEFAULT_TRACK
vehicle: race-car
# controller, compensation, compute_delay, actuation_delay: the defaults of every
# scenario (plan-a, full, paper, 0.03 s: the paper's setting; dartmpc.sim.scenario)
laps: 1
seed: 0
t_max: null            # 2.5 x racing-line lap time (at least 60 s)
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null     # next cycle starts when the previous finishes
measurement_noise: null
process_noise: null
start: {s: 0.0, e: null, v: null}
controller_config: {}
opponents: []
