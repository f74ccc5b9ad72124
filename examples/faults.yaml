# The fault campaign (issue 22 item 6): every fault kind of dartmpc.sim.faults x levels x the
# compensation modes full / computation / none x seeds 0-4, on dart-short's first corner: the
# lap's flying start, each fault striking at s = 110 m (the braking zone before the corner at
# s = 140-190 m), the run cut at t_max = 8 s (past the corner's exit). The null entry is the
# fault-free run (level 0 of every fault in the report).
# Run it yourself (555 runs, roughly half an hour on 2 idle cores):
#   dartmpc sweep examples/faults.yaml      -> out/sweep-faults/faults.md (and faults.json)
# The README's block runs the smaller examples/faults_quick.yaml + faults_quick_noise.yaml.
name: faults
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
  - {kind: compute_spike, s: 110, cycles: 5, levels: [3, 6, 12, 25]}
  - {kind: dropped_cycles, s: 110, levels: [3, 10, 20, 40]}
  - {kind: measurement_dropout, s: 110, levels: [10, 30, 60, 120]}
  - {kind: localisation_jump, s: 110, duration: 1.0, levels: [0.5, 1.0, 2.0, 4.0]}
  - {kind: process_noise, s: 110, levels: [2.0, 4.0, 8.0, 16.0]}
  - {kind: actuation_delay, s: 110, levels: [0.05, 0.1, 0.2, 0.3]}
  - {kind: friction_drop, s: 110, length: 80, levels: [0.1, 0.2, 0.3, 0.5]}
  - {kind: steer_rate_limit, s: 110, levels: [0.5, 0.7, 0.85, 0.95]}
  - {kind: solver_failure, s: 110, levels: [3, 10, 20, 40]}
