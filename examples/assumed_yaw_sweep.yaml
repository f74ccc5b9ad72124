# Told the truth vs estimating t_a and K_delta online (`auto`) on a car without a
# steering-angle sensor (the yaw-rate path, examples/lap_no_steering_angle.yaml), the
# preset's K_delta. Plan A, full compensation, the paper's computation delays, on dart-short.
# Run: dartmpc sweep examples/assumed_yaw_sweep.yaml --workers 1
name: assumed-yaw-sweep
scenario: lap_no_steering_angle.yaml
tracks: [dart-short]
controllers: [plan-a]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03, 0.15, 0.2]
assumed_actuation_delays: [null, auto]
assumed_steering_lags: [null, auto]
paired_assumptions: true
seeds: [0, 1]
laps: 1
