# The README's quick fault campaign: examples/faults.yaml with two levels per fault (one
# below and one at or above where full first failed in a seed-0 scan) and seeds 0-1; the
# random process noise has its own file with seeds 0-4 (faults_quick_noise.yaml).
# Run: dartmpc sweep examples/faults_quick.yaml   -> out/sweep-faults-quick/faults.md
name: faults-quick
scenario: lap
tracks: [dart-short]
controllers: [plan-a]
compensations: [full, computation, none]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0, 1]
t_max: 8.0
faults:
  - null
  - {kind: compute_spike, s: 110, cycles: 5, levels: [6, 12]}
  - {kind: dropped_cycles, s: 110, levels: [10, 40]}
  - {kind: measurement_dropout, s: 110, levels: [30, 120]}
  - {kind: localisation_jump, s: 110, duration: 1.0, levels: [1.0, 2.0]}
  - {kind: actuation_delay, s: 110, levels: [0.1, 0.2]}
  - {kind: friction_drop, s: 110, length: 80, levels: [0.2, 0.5]}
  - {kind: steer_rate_limit, s: 110, levels: [0.85, 0.95]}
  - {kind: solver_failure, s: 110, levels: [20, 40]}
