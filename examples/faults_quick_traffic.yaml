# The README's quick fault campaign with an opponent: sudden-braking (dart-gp's main straight,
# the opponent 25 m ahead brakes at mu g at t = 2 s) with each fault striking at that moment,
# seeds 0-1, one level per fault (the lap campaign's larger one). Collisions count as
# failures (the report's physics check looks at the track boundary only, not at the
# opponent: no avoidable/unavoidable label here).
# Run: dartmpc sweep examples/faults_quick_traffic.yaml   -> out/sweep-faults-quick-traffic/faults.md
name: faults-quick-traffic
scenario: sudden-braking
tracks: [dart-gp]
controllers: [plan-a]
compensations: [full, computation, none]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0, 1]
faults:
  - null
  - {kind: solver_failure, t: 2.0, levels: [40]}
  - {kind: localisation_jump, t: 2.0, duration: 1.0, levels: [2.0]}
  - {kind: compute_spike, t: 2.0, cycles: 5, levels: [12]}
