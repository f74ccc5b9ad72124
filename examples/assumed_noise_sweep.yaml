# Told the truth vs estimating t_a and K_delta online (`auto`) with 1 mrad noise on the
# measured steering angle (examples/lap_steering_noise.yaml), the preset's K_delta. Plan A,
# full compensation, the paper's computation delays, on dart-short.
# Run: dartmpc sweep examples/assumed_noise_sweep.yaml --workers 1
name: assumed-noise-sweep
scenario: lap_steering_noise.yaml
tracks: [dart-short]
controllers: [plan-a]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03, 0.15]
assumed_actuation_delays: [null, auto]
assumed_steering_lags: [null, auto]
paired_assumptions: true
seeds: [0, 1]
laps: 1
