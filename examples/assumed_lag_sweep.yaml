# Told the truth vs told the preset (t_a 0.03 s, K_delta 11 1/s) vs estimating both online
# (`auto`), as the true steering lag K_delta varies, at t_a = 0.03 s and 0.1 s. Plan A, full
# compensation, the paper's computation delays, on dart-short.
# Run: dartmpc sweep examples/assumed_lag_sweep.yaml --workers 1
name: assumed-lag-sweep
scenario: lap
tracks: [dart-short]
controllers: [plan-a]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03, 0.1]
steering_lags: [5, 30]
assumed_actuation_delays: [null, 0.03, auto]
assumed_steering_lags: [null, 11, auto]
paired_assumptions: true
seeds: [0, 1]
laps: 1
