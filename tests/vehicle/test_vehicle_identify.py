"""Identification experiments recover the plant's parameters."""

import numpy as np
import pytest

from dartmpc.errors import ConfigError
from dartmpc.vehicle.identify import (
    IdentifiedParams,
    identify_all,
    identify_grip,
    identify_lateral,
    identify_pedal,
    identify_steering,
)
from dartmpc.vehicle.params import PASSENGER_CAR, RACE_CAR
from dartmpc.vehicle.tyre import magic_formula

PRESETS = [RACE_CAR, PASSENGER_CAR]


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_identify_steering_recovers_preset(p):
    res = identify_steering(p)
    assert res["K_delta_1ps"] == pytest.approx(p.K_delta, rel=0.05)
    assert res["rmse_rad"] < 1e-3 * res["step_rad"]
    assert res["t"].shape == res["delta_a"].shape == res["delta_fit"].shape


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_identify_steering_robust_to_noise_and_rate_limit(p):
    noisy = identify_steering(p, noise_rad=2e-4, rng=np.random.default_rng(1))
    assert noisy["K_delta_1ps"] == pytest.approx(p.K_delta, rel=0.05)
    big = 2.0 * p.delta_rate_max / p.K_delta          # initial rate twice the limit
    limited = identify_steering(p, step_rad=big)
    assert limited["K_delta_1ps"] == pytest.approx(p.K_delta, rel=0.05)
    with pytest.raises(ConfigError):
        identify_steering(p, step_rad=2 * p.delta_max)


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_identify_pedal(p):
    res = identify_pedal(p)
    assert res["c_drag"] == pytest.approx(p.c_drag, rel=0.01)
    assert res["c_roll"] == pytest.approx(p.c_roll, rel=0.01)
    assert res["r2"] > 0.8
    # braking is stronger than driving; the one-gain K_p lies between both
    assert res["K_p_drive"] < res["K_p"] < res["K_p_brake"]
    assert res["K_f"] > 0


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_identify_lateral_recovers_linear_stiffness(p):
    res = identify_lateral(p)
    assert res["Cf"] == pytest.approx(p.Cf, rel=0.03)
    assert res["Cr"] == pytest.approx(p.Cr, rel=0.03)


def test_identify_all_is_cached_and_complete():
    a = identify_all(PASSENGER_CAR)
    assert identify_all(PASSENGER_CAR) is a
    assert isinstance(a, IdentifiedParams)
    assert a.K_delta == pytest.approx(30.0, rel=0.05)
    assert (a.m, a.lf, a.lr, a.width, a.length) == (1450.0, 1.2, 1.5, 1.76, 4.54)
    assert a.Cf > 0 and a.Cr > 0 and a.K_p > 0
    assert a.Fyf_max > 0 and a.Fyr_max > 0


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_identify_grip_finds_the_axles_peak_force(p):
    # the ramp-steer passes the limit: the car reaches (nearly) mu g, and the fitted tyres'
    # peaks match mu Fz per axle
    la = identify_lateral(p)
    res = identify_grip(p, la["Cf"], la["Cr"])
    assert res["Fyf_max"] == pytest.approx(p.mu * p.Fz_f, rel=0.03)
    assert res["Fyr_max"] == pytest.approx(p.mu * p.Fz_r, rel=0.03)
    assert res["max_ay_mps2"] > 0.9 * p.mu * 9.81
    assert res["rmse_N"] < 0.01 * max(res["Fyf_max"], res["Fyr_max"])
    # the fit reproduces the plant's Pacejka forces near the limit (the plant's E is not in it)
    for C_a, D, shape, alpha, fy in ((la["Cf"], res["Fyf_max"], res["shape_f"], res["alpha_f"],
                                      res["Fy_f"]),
                                     (la["Cr"], res["Fyr_max"], res["shape_r"], res["alpha_r"],
                                      res["Fy_r"])):
        near = fy > 0.8 * D
        assert near.sum() > 20
        np.testing.assert_allclose(magic_formula(alpha[near], C_a, D, shape)[0], fy[near],
                                   rtol=0.02)
