"""Vehicle parameter presets and their derived quantities."""

from dataclasses import replace

import pytest

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import PASSENGER_CAR, RACE_CAR, G, get_vehicle


def test_presets_have_documented_actuator_bandwidths():
    assert RACE_CAR.K_delta == 11.0 and PASSENGER_CAR.K_delta == 30.0
    assert get_vehicle("race-car") is RACE_CAR and get_vehicle("passenger-car") is PASSENGER_CAR


@pytest.mark.parametrize("p", [RACE_CAR, PASSENGER_CAR], ids=lambda p: p.name)
def test_derived_properties(p):
    assert p.wheelbase == pytest.approx(p.lf + p.lr)
    assert p.Fz_f + p.Fz_r == pytest.approx(p.m * G)
    assert p.Cf == pytest.approx(p.B * p.C * p.mu * p.Fz_f)
    # both presets mildly understeer (0.2 .. 4 deg/g)
    deg_per_g = p.understeer_gradient * G * 180 / 3.141592653589793
    assert 0.2 < deg_per_g < 4.0


def test_invalid_parameters_raise_config_error():
    with pytest.raises(ConfigError):
        replace(RACE_CAR, m=-1.0)
    with pytest.raises(ConfigError):
        replace(RACE_CAR, brake_front_share=1.5)
    with pytest.raises(ConfigError, match="unknown vehicle"):
        get_vehicle("bus")
