# The README's quick fault campaign, random part: process noise from s = 110 m on dart-short's
# first corner, seeds 0-4 (the fault-free runs too: level 0 of every fault in the report).
# Run: dartmpc sweep examples/faults_quick_noise.yaml   -> out/sweep-faults-quick-noise/faults.md
name: faults-quick-noise
scenario: lap
tracks: [dart-short]
controllers: [plan-a]
compensations: [full, computation, none]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0, 1, 2, 3, 4]
t_max: 8.0
faults:
  - null
  - {kind: process_noise, s: 110, levels: [4.0, 16.0]}
