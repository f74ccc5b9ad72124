# Every controller on the built-in circuits with the computation delay measured on the
# controller's own wall clock (``measured``) and t_a = 30 ms: the real-time proof of
# benchmarks/bench_cycle.py (wall time vs simulated time, safety with full compensation).
# Not reproducible run to run (wall clock).
name: measured-builtin
scenario: lap
tracks: [dart-gp, dart-short]
controllers: [plan-a, plan-b, pure-pursuit, le-only]
compensations: [full]
compute_delays: [measured]
actuation_delays: [0.03]
seeds: [0]
laps: 1
