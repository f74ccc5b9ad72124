# Paper, "Static obstacle avoidance (non-racing)" (Gazebo, Prius): the passenger car drives in
# the right lane of the two-lane road `dart-road` (reference = road centre, lanes 3.5 m, the
# right lane's centre at e = -1.75 m) at about 12 m/s through a left bend (s ~ 130-215 m);
# a parked car (4.5 x 1.8 m) stands in the right lane just after the bend. Plan A's obstacle
# layer plans around it (left lane) and returns. Finished 40 m past the parked car (goal).
name: static-obstacle
description: passenger car on dart-road, parked car in its lane after a bend (Plan A)
track: dart-road
vehicle: passenger-car
# controller, compensation, compute_delay, actuation_delay: the defaults of every
# scenario (plan-a, full, paper, 0.03 s: the paper's setting; dartmpc.sim.scenario)
laps: 1
seed: 0
t_max: 25.0
low_level_hz: 100.0
plant_dt: 0.002
cycle_period: null
measurement_noise: null
process_noise: null
start: {s: 100.0, e: -1.75, v: 12.0}
controller_config:
  e1_offset: -1.75     # drive in the right lane
  speed_scale: 0.3     # 40 m/s road profile -> 12 m/s on straights
  combined_slip: false # measured with it (front-driven road car, braking to a stop beside the
                       # obstacle): mode none 1 violation (2.06 m), 131 fallback cycles; without: 0
opponents:
  - {name: parked-car, kind: obstacle, s: 250.0, e: -1.75, length: 4.5, width: 1.8}
goal: {past: parked-car, distance: 40.0}   # back in its lane 40 m past the parked car
