# A small campaign: Plan A with and without delay compensation over actuation delays.
# Run: dartmpc sweep examples/delay_sweep.yaml --workers 2   (resumable; results in sweep-delay-sweep/)
name: delay-sweep
scenario: lap
tracks: [dart-short]
controllers: [plan-a]
compensations: [none, full]
compute_delays: [paper]
actuation_delays: [0.0, 0.05, 0.1]
seeds: [0]
laps: 1
