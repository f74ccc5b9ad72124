# One flying lap (the built-in `lap`) with a noisy steering-angle sensor: 1 mrad (0.06 deg)
# standard deviation on the measured road-wheel angle, every other measurement exact. Used by
# examples/assumed_noise_sweep.yaml. Run: dartmpc run examples/lap_steering_noise.yaml
name: lap-steering-noise
description: one flying lap with 1 mrad noise on the measured steering angle
vehicle: race-car
laps: 1
seed: 0
#                  x  y  psi vx vy r  delta (PlantState layout, SI)
measurement_noise: [0, 0, 0, 0, 0, 0, 0.001]
start: {s: 0.0, e: null, v: null}
