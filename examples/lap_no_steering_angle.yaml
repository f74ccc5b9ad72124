# One flying lap (the built-in `lap`) of a car without a steering-angle sensor: the controller
# models the angle from its commands, and `auto` estimates t_a and K_delta from the measured
# yaw rate (dartmpc.actuation, signal yaw). Used by examples/assumed_yaw_sweep.yaml.
# Run: dartmpc run examples/lap_no_steering_angle.yaml (= dartmpc run lap --no-steering-angle)
name: lap-no-steering-angle
description: one flying lap without a steering-angle sensor
vehicle: race-car
laps: 1
seed: 0
steering_measured: false
start: {s: 0.0, e: null, v: null}
