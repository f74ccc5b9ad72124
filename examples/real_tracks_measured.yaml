# The 25 real circuits of the TUM racetrack database, Plan A and Plan B with full compensation, the
# computation delay = the controller's own measured wall-clock time (issue 19: measured mode
# is the proof), t_a = 30 ms, one seed. Not reproducible run to run (wall clock). Paths are
# relative to this file (the data lives outside the repo).
name: real-tracks-measured
scenario: lap
tracks:
  - ../../shared/data/racetrack-database/tracks/Austin.csv
  - ../../shared/data/racetrack-database/tracks/BrandsHatch.csv
  - ../../shared/data/racetrack-database/tracks/Budapest.csv
  - ../../shared/data/racetrack-database/tracks/Catalunya.csv
  - ../../shared/data/racetrack-database/tracks/Hockenheim.csv
  - ../../shared/data/racetrack-database/tracks/IMS.csv
  - ../../shared/data/racetrack-database/tracks/Melbourne.csv
  - ../../shared/data/racetrack-database/tracks/MexicoCity.csv
  - ../../shared/data/racetrack-database/tracks/Montreal.csv
  - ../../shared/data/racetrack-database/tracks/Monza.csv
  - ../../shared/data/racetrack-database/tracks/MoscowRaceway.csv
  - ../../shared/data/racetrack-database/tracks/Norisring.csv
  - ../../shared/data/racetrack-database/tracks/Nuerburgring.csv
  - ../../shared/data/racetrack-database/tracks/Oschersleben.csv
  - ../../shared/data/racetrack-database/tracks/Sakhir.csv
  - ../../shared/data/racetrack-database/tracks/SaoPaulo.csv
  - ../../shared/data/racetrack-database/tracks/Sepang.csv
  - ../../shared/data/racetrack-database/tracks/Shanghai.csv
  - ../../shared/data/racetrack-database/tracks/Silverstone.csv
  - ../../shared/data/racetrack-database/tracks/Sochi.csv
  - ../../shared/data/racetrack-database/tracks/Spa.csv
  - ../../shared/data/racetrack-database/tracks/Spielberg.csv
  - ../../shared/data/racetrack-database/tracks/Suzuka.csv
  - ../../shared/data/racetrack-database/tracks/YasMarina.csv
  - ../../shared/data/racetrack-database/tracks/Zandvoort.csv
controllers: [plan-a, plan-b]   # Plan B too (issue 19: "every controller"); its lap costs
                                # about as much wall time as Plan A's (docs/results/measured-campaign.md)
compensations: [full]
compute_delays: [measured]
actuation_delays: [0.03]
seeds: [0]
laps: 1
