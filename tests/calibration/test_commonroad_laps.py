"""Slow tier: calibrated on a foreign plant (CommonRoad, BMW 320i), the controllers lap."""

import pytest

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("plant", ["commonroad-st", "commonroad-std"])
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


def test_mb_blow_up_ends_cleanly():
    """The multi-body model spins and returns a non-finite state under Plan A on dart-short
    (inside wheels lock under trail braking, the inside rear spins at the exit): the run ends
    with its partial log, never a traceback."""
    pytest.importorskip("vehiclemodels")
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-short", "vehicle": "sedan",
                               "plant": "commonroad-mb", "controller": "plan-a",
                               "compute_delay": "paper", "actuation_delay": 0.03},
                       progress=False)
    assert res["stop_reason"] in ("completed", "non-finite state", "off track")
