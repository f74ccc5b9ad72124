# The 25 real circuits (examples/real_tracks.yaml) on the CommonRoad drift model of the BMW
# 320i (sedan spec sheet, plant commonroad-std, calibrated on the plant), Plan A full.
name: real-tracks-std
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
vehicles: [sedan]
plants: [commonroad-std]
controllers: [plan-a]
compensations: [full]
compute_delays: [paper]
actuation_delays: [0.03]
seeds: [0]
laps: 1
