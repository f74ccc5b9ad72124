"""Every plant behind the plant protocol (dartmpc.plants): one parametrised behaviour test."""

import math

import numpy as np
import pytest

from dartmpc.errors import ConfigError
from dartmpc.plants import Plant, make_plant, parse_plant
from dartmpc.vehicle import get_vehicle, initial_state

SPECS = ["dartmpc", "commonroad-ks", "commonroad-st", "commonroad-std", "commonroad-mb"]


@pytest.fixture(params=SPECS)
def plant(request):
    if request.param != "dartmpc":
        pytest.importorskip("vehiclemodels")
        return make_plant(request.param, None)
    return make_plant("dartmpc", get_vehicle("sedan") if _has_cr() else get_vehicle("passenger-car"))


def _has_cr():
    try:
        import vehiclemodels  # noqa: F401
    except ImportError:
        return False
    return True


def test_protocol_shape_and_exact_event_times(plant):
    assert isinstance(plant, Plant) and plant.delta_max > 0
    x0 = plant.reset(initial_state(v=15.0))
    assert x0.shape == (7,) and np.isfinite(x0).all()
    one = plant.advance(plant.reset(x0), (0.02, 0.3), 0.0137)
    x = plant.reset(x0)
    for h in (0.004, 0.0097):      # the same integration split differently: same end time
        x = plant.advance(x, (0.02, 0.3), h)
    assert np.allclose(one, x, atol=1e-3) and np.isfinite(plant.signals().get("beta_rad", 0.0))


def test_straight_coast_stays_straight_and_servo_lags(plant):
    x = plant.reset(initial_state(v=15.0))
    x = plant.advance(x, (0.0, 0.0), 1.0)
    # (the CommonRoad Pacejka tyre has small offsets p_hy1, p_vy1: millimetres of drift)
    assert abs(x[1]) < 0.01 and abs(x[2]) < 1e-3 and 14.0 < x[3] <= 15.0 + 1e-9
    x = plant.advance(x, (0.01, 0.0), 0.05)   # a small step: below the rate limit
    assert 0.003 < x[6] < 0.01                  # follows, with a lag


def test_brakes_to_a_stop_and_never_reverses(plant):
    x = plant.reset(initial_state(v=5.0))
    for _ in range(60):
        x = plant.advance(x, (0.0, -1.0), 0.05)
    assert np.isfinite(x).all() and -0.02 <= x[3] < 0.05    # STD creeps by mm/s at rest
    assert math.hypot(x[0], x[1]) < 5.0


def test_turning_left_turns_left(plant):
    x = plant.reset(initial_state(v=10.0))
    for _ in range(100):
        x = plant.advance(x, (0.05, 0.05), 0.02)
    assert x[2] > 0.2 and x[5] > 0 and x[1] > 0


def test_plant_spec_grammar():
    assert parse_plant("commonroad-std").text == "commonroad-std:2"
    assert parse_plant("commonroad-mb:1").text == "commonroad-mb:1"
    assert parse_plant("commonroad-st:2,steer_rate=0.8").steer_rate == 0.8
    for bad in ("carla", "commonroad-xx", "commonroad-st:9", "commonroad-st:2,turbo=1",
                "commonroad-st:a", "commonroad-st:2,servo=-1"):
        with pytest.raises(ConfigError):
            parse_plant(bad)


def test_steer_rate_option_sets_the_rate_limit():
    pytest.importorskip("vehiclemodels")
    fast = make_plant("commonroad-st:2,steer_rate=0.8", None)
    slow = make_plant("commonroad-st", None)
    xs = [p.advance(p.reset(initial_state(v=10.0)), (0.5, 0.0), 0.25) for p in (slow, fast)]
    assert xs[0][6] == pytest.approx(0.4 * 0.25, rel=1e-6)
    assert xs[1][6] == pytest.approx(0.8 * 0.25, rel=1e-6)


def test_noise_is_only_for_the_dartmpc_plant():
    pytest.importorskip("vehiclemodels")
    from dartmpc.vehicle import ProcessNoise

    with pytest.raises(ConfigError, match="process noise"):
        make_plant("commonroad-st", None, noise=ProcessNoise(ax=0.1),
                   rng=np.random.default_rng(0))
