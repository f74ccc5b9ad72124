# README block 'commonroad' (scripts/readme_blocks/vehicles.py): one tier of the grid of
# examples/commonroad.yaml, run in priority order (2 shared cores). Sedan spec sheet
# (CommonRoad parameter set 2, BMW 320i), each plant calibrated on itself (cached), paper's
# delays, seed 0, one lap. Paths are relative to this file.
name: cr_real_none_08
scenario: lap
tracks: [../../../shared/data/racetrack-database/tracks/Spielberg.csv, ../../../shared/data/racetrack-database/tracks/Monza.csv]
vehicles: [sedan]
plants: ['commonroad-st:2,steer_rate=0.8', 'commonroad-std:2,steer_rate=0.8', 'commonroad-mb:2,steer_rate=0.8']
controllers: [plan-a, plan-b]
compensations: [none]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0]
laps: 1
