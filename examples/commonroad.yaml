# Plan A and Plan B with full compensation (and Plan A without) at the paper's delays on the
# CommonRoad models of the BMW 320i (parameter set 2; steering rate as shipped, 0.4 rad/s,
# and 0.8 rad/s). Each plant is calibrated once (cached by content hash) before its runs.
# Paths are relative to this file (the TUM data lives outside the repo).
name: commonroad
scenario: lap
tracks:
  - dart-short
  - ../../shared/data/racetrack-database/tracks/Spielberg.csv
  - ../../shared/data/racetrack-database/tracks/Monza.csv
vehicles: [sedan]
plants:
  - commonroad-st
  - commonroad-std
  - commonroad-mb
  - commonroad-st:2,steer_rate=0.8
  - commonroad-std:2,steer_rate=0.8
  - commonroad-mb:2,steer_rate=0.8
controllers: [plan-a, plan-b]
compensations: [full, none]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0]
laps: 1
