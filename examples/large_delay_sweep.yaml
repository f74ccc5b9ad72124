# Plan A, full compensation, told a large actuation delay t_a (the paper's computation delays):
# the reference slows by sqrt(T_v / T) once the reaction time T = t_a + bound + 1/K_delta
# exceeds the validated one (PlanAConfig.reaction_time). Both built-in circuits, seed 0.
# Run: dartmpc sweep examples/large_delay_sweep.yaml --workers 1
name: large-delay-sweep
scenario: lap
tracks: [dart-short, dart-gp]
controllers: [plan-a]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03, 0.1, 0.15, 0.2, 0.3]
seeds: [0]
laps: 1
