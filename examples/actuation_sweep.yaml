# Where does each compensation mode first fail? Plan A on the default circuit at the paper's
# computation delays, actuation delay 0-0.2 s. Run: dartmpc sweep examples/actuation_sweep.yaml
name: actuation-sweep
scenario: lap
tracks: [dart-gp]
controllers: [plan-a]
compensations: [none, computation, full]
compute_delays: [paper]
actuation_delays: [0.0, 0.05, 0.1, 0.15, 0.2]
seeds: [0]
laps: 1
