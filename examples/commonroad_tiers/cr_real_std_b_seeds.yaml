# README block 'commonroad' (scripts/readme_blocks/vehicles.py): one tier of the grid of
# examples/commonroad.yaml, run in priority order (2 shared cores). Sedan spec sheet
# (CommonRoad parameter set 2, BMW 320i), each plant calibrated on itself (cached), paper's
# delays, one lap. Plan B full on the drift model (STD) at both steering rates on seeds 1
# and 2 (its seed-0 cells are in cr_real_std_b and cr_real_08): the braking-stability cells
# that are clean on seed 0 and not on every seed. Paths are relative to this file.
name: cr_real_std_b_seeds
scenario: lap
tracks: [../../../shared/data/racetrack-database/tracks/Spielberg.csv, ../../../shared/data/racetrack-database/tracks/Monza.csv]
vehicles: [sedan]
plants: [commonroad-std, 'commonroad-std:2,steer_rate=0.8']
controllers: [plan-b]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [1, 2]
laps: 1
