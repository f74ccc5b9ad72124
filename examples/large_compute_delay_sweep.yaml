# Plan A, full compensation, constant computation delays up to 0.3 s (t_a the paper's 0.03 s).
# Run: dartmpc sweep examples/large_compute_delay_sweep.yaml --workers 1
name: large-compute-delay-sweep
scenario: lap
tracks: [dart-short, dart-gp]
controllers: [plan-a]
compensations: [full]
compute_delays: ["const:0.1", "const:0.2", "const:0.3"]
actuation_delays: [0.03]
seeds: [0]
laps: 1
