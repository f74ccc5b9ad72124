# The 1:10 F1TENTH car (preset f1tenth) on the 1:10 Spielberg circuit of the F1TENTH
# community's racetracks (../shared/data/f1tenth-racetracks; path relative to this file),
# Plan A with full compensation at the paper's delays, calibrated on its plant.
name: f1tenth-lap
track: ../../shared/data/f1tenth-racetracks/tracks/Spielberg.csv
vehicle: f1tenth
controller: plan-a
compensation: full
compute_delay: paper
actuation_delay: 0.03
