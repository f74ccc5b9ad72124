# Computation-delay scale: Plan A on the default circuit with computation delays of
# normal(mean, 20 % std) at growing means, actuation delay 0.03 s.
# Run: dartmpc sweep examples/compute_sweep.yaml
name: compute-sweep
scenario: lap
tracks: [dart-gp]
controllers: [plan-a]
compensations: [none, computation, full]
compute_delays: ["normal:0.05,0.01", "normal:0.1,0.02", "normal:0.15,0.03", "normal:0.2,0.04"]
actuation_delays: [0.03]
seeds: [0]
laps: 1
