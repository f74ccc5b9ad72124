"""Slow tier: calibrated on a foreign plant (CommonRoad, BMW 320i), the controllers lap."""

import json

import pytest

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("plant", ["commonroad-st", "commonroad-std", "commonroad-mb"])
@pytest.mark.parametrize("controller", ["plan-a", "plan-b"])
def test_calibrated_controllers_lap_dart_short_on_commonroad_with_zero_violations(plant,
                                                                                  controller):
    pytest.importorskip("vehiclemodels")
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-short", "vehicle": "sedan", "plant": plant,
                               "controller": controller, "compensation": "full",
                               "compute_delay": "paper", "actuation_delay": 0.03},
                       progress=False)
    assert res["completed"] and res["boundary_violations"] == 0, res["stop_reason"]
    assert res["plant"] == f"{plant}:2" and res["vehicle"] == "sedan"


def test_raw_mb_blow_up_ends_cleanly_with_its_partial_log(tmp_path):
    """The multi-body model without the adapter's ABS and traction control
    (``slip_control=0``) spins under Plan A on dart-short and returns a non-finite state: the
    run stops with stop_reason "non-finite state", its partial log and result.json, never a
    traceback."""
    pytest.importorskip("vehiclemodels")
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-short", "vehicle": "sedan",
                               "plant": "commonroad-mb:2,slip_control=0", "controller": "plan-a",
                               "compute_delay": "paper", "actuation_delay": 0.03},
                       out_dir=tmp_path, progress=False)
    assert res["stop_reason"] == "non-finite state" and not res["completed"]
    assert json.loads((tmp_path / "result.json").read_text())["stop_reason"] == "non-finite state"
    rows = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert len(rows) > 100 and "nan" not in "".join(rows[1:]).lower()
    assert "plant_omega" in rows[0]     # the hidden wheel speeds are logged


@pytest.mark.parametrize(("plant", "seed"), [
    ("commonroad-std", 0), ("commonroad-std:2,steer_rate=0.8", 0), ("commonroad-std", 2)])
def test_plan_b_laps_spielberg_on_the_drift_model_with_zero_violations(plant, seed, shared_data):
    """CommonRoad's drift model (STD) of the BMW 320i turns yaw-unstable under braking above
    its calibrated brake-stable speed: Plan B's profile capped there and its guard braking at
    most at the calibrated pedal above it lap Spielberg on seed 0 (before: off track at
    32.9 s / 39.0 s, the car spun braking from 50 m/s into the kink before turn 3). Seed 2
    with the guard on the calibrated two-gain pedal map (before, on one gain: spun at
    125.9 s braking in the bend before the last corner; docs/tuning.md, "Plan B")."""
    pytest.importorskip("vehiclemodels")
    from dartmpc.sim.run import run_scenario

    track = shared_data / "racetrack-database" / "tracks" / "Spielberg.csv"
    res = run_scenario("lap", {"track": str(track), "vehicle": "sedan", "plant": plant,
                               "controller": "plan-b", "compensation": "full",
                               "compute_delay": "paper", "actuation_delay": 0.03, "seed": seed},
                       progress=False)
    assert res["completed"] and res["boundary_violations"] == 0, res["stop_reason"]
    assert res["fallback_cycles"] == 0


def test_plan_a_laps_zandvoort_on_the_drift_model_without_a_low_grip_fallback(shared_data):
    """The STD sedan reverses its steering at 38 m/s (Zandvoort, s ≈ 2020 m) with its yaw
    lagging the wheel: the grip monitor on the model's steady-state response to the steering
    read that as low grip, the braking fallback found the line lost on the "measured" grip and
    braked straight at 33 m/s, which spun the car off track at 68.9 s. On the slip angles'
    ask (dartmpc.control.grip): clean, 0 fallback cycles, no detection."""
    pytest.importorskip("vehiclemodels")
    from dartmpc.sim.run import run_scenario

    track = shared_data / "racetrack-database" / "tracks" / "Zandvoort.csv"
    res = run_scenario("lap", {"track": str(track), "vehicle": "sedan",
                               "plant": "commonroad-std", "controller": "plan-a",
                               "compensation": "full", "compute_delay": "paper",
                               "actuation_delay": 0.03, "seed": 0}, progress=False)
    assert res["completed"] and res["boundary_violations"] == 0, res["stop_reason"]
    assert res["grip_monitor"]["detections"] == 0 and res["fallback_cycles"] == 0
