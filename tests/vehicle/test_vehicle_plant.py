"""Behaviour of the nonlinear single-track plant."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError
from dartmpc.vehicle.identify import steady_cornering
from dartmpc.vehicle.params import PASSENGER_CAR, RACE_CAR, G
from dartmpc.vehicle.plant import (
    V_KIN_HI,
    V_KIN_LO,
    Plant,
    PlantState,
    ProcessNoise,
    initial_state,
)

S = PlantState
PRESETS = [RACE_CAR, PASSENGER_CAR]


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
@pytest.mark.parametrize("delta", [0.012, 0.018, 0.025])
def test_understeer_gradient_matches_linear_bicycle(p, delta):
    xs = steady_cornering(p, 18.0, delta)
    vx, r = xs[S.VX], xs[S.R]
    ay = vx * r
    assert 0.09 * G < ay < 0.3 * G
    k_us = (delta - p.wheelbase * r / vx) / ay
    assert k_us == pytest.approx(p.understeer_gradient, rel=0.05)


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_steering_rate_and_angle_limits(p):
    plant = Plant(p)
    x = initial_state(v=10.0)
    d = [x[S.DELTA]]
    for cmd in (5.0, -5.0, 0.1, -0.3):          # beyond the angle limit, then reversals
        for _ in range(300):
            x = plant.advance(x, (cmd, 0.0), 0.004)
            d.append(x[S.DELTA])
    d = np.asarray(d)
    assert np.max(np.abs(d)) <= p.delta_max + 1e-12
    assert np.max(np.abs(d)) > 0.99 * p.delta_max          # the limit is reached
    assert np.max(np.abs(np.diff(d))) / 0.004 <= p.delta_rate_max * (1 + 1e-9)
    assert np.max(np.abs(np.diff(d))) / 0.004 > 0.99 * p.delta_rate_max


def test_unlimited_step_is_first_order():
    plant = Plant(RACE_CAR)
    x = plant.advance(initial_state(v=10.0), (0.05, 0.0), 0.2)   # K*0.05 < rate limit
    assert x[S.DELTA] == pytest.approx(0.05 * (1 - math.exp(-11.0 * 0.2)), rel=1e-8)


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_standstill_is_stable(p):
    plant = Plant(p)
    x0 = initial_state()
    for ped in (-1.0, -0.2, 0.0):
        x = plant.advance(x0, (0.3, ped), 10.0)
        np.testing.assert_array_equal(x[:S.DELTA], x0[:S.DELTA])
    # braking from speed comes to rest and stays there, never reversing
    x, vmin = initial_state(v=5.0), 5.0
    for _ in range(100):
        x = plant.advance(x, (0.0, -1.0), 0.05)
        vmin = min(vmin, x[S.VX])
    assert vmin > -1e-9 and abs(x[S.VX]) < 1e-3
    assert np.all(np.isfinite(x))


@pytest.mark.parametrize("v_target", [0.3, 1.0, 2.0])
def test_low_speed_turn_is_kinematic_without_singularity(v_target):
    p = PASSENGER_CAR
    plant = Plant(p)
    x = initial_state(v=0.0)
    for _ in range(400):                        # pull away from rest on full lock
        ped = min(1.0, max(0.0, 0.05 + 0.5 * (v_target - x[S.VX])))
        x = plant.advance(x, (0.5, ped), 0.02)
        assert np.all(np.isfinite(x))
    assert x[S.VX] == pytest.approx(v_target, rel=0.2)
    r_kin = x[S.VX] * math.tan(x[S.DELTA]) / p.wheelbase
    assert x[S.R] == pytest.approx(r_kin, rel=0.05)
    assert V_KIN_LO < V_KIN_HI < 2.0           # the 2 m/s case runs the dynamic model


@pytest.mark.parametrize("p", PRESETS, ids=lambda p: p.name)
def test_coasting_decelerates_by_drag_and_rolling(p):
    plant = Plant(p)
    x = initial_state(v=30.0)
    vs = [30.0]
    for _ in range(100):
        x = plant.advance(x, (0.0, 0.0), 0.01)
        vs.append(x[S.VX])
    vs = np.asarray(vs)
    assert np.all(np.diff(vs) < 0)
    # energy balance: kinetic energy lost = work of drag + rolling resistance
    ke = 0.5 * p.m * (vs[0] ** 2 - vs[-1] ** 2)
    vm = 0.5 * (vs[1:] + vs[:-1])
    work = np.sum((p.c_drag * vm ** 2 + p.c_roll) * vm * 0.01)
    assert ke == pytest.approx(work, rel=1e-4)
    assert x[S.VY] == 0.0 and x[S.R] == 0.0 and x[S.Y] == 0.0


def test_power_and_friction_limits():
    p = RACE_CAR
    plant = Plant(p)
    v = 60.0
    a = plant.derivative(initial_state(v=v), (0.0, 1.0))[S.VX]
    assert a == pytest.approx((p.P_max / v - p.c_drag * v * v - p.c_roll) / p.m, rel=1e-6)
    a_brake = plant.derivative(initial_state(v=v), (0.0, -1.0))[S.VX]
    assert -p.mu * G - p.c_drag * v * v / p.m <= a_brake < -0.8 * p.F_brake_max / p.m
    # no drive above the speed limiter
    a_lim = plant.derivative(initial_state(v=p.v_max + 1.0), (0.0, 1.0))[S.VX]
    assert a_lim < 0


def test_derivative_matches_small_step():
    plant = Plant(PASSENGER_CAR)
    x = np.array([1.0, 2.0, 0.3, 12.0, 0.2, 0.15, 0.02])
    u = (0.04, 0.3)
    h = 1e-6
    fd = (plant.advance(x, u, h) - x) / h
    np.testing.assert_allclose(fd, plant.derivative(x, u), rtol=1e-4, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(min_value=0, max_value=40), min_size=1, max_size=6),
       st.floats(min_value=-0.3, max_value=0.3), st.floats(min_value=-1.0, max_value=1.0))
def test_split_advance_on_grid_equals_one_call(pieces, delta, ped):
    plant = Plant(RACE_CAR, dt=0.002)
    x0 = initial_state(v=20.0)
    whole = plant.advance(x0, (delta, ped), sum(pieces) * 0.002)
    x = x0
    for k in pieces:
        x = plant.advance(x, (delta, ped), k * 0.002)
    np.testing.assert_allclose(x, whole, rtol=0, atol=1e-12)


def test_fractional_steps_hit_event_times_exactly():
    plant = Plant(RACE_CAR, dt=0.002)
    x0 = initial_state(v=20.0)
    fine = Plant(RACE_CAR, dt=1e-4).advance(x0, (0.1, 0.5), 0.0137)
    x = plant.advance(x0, (0.1, 0.5), 0.0137)                  # 6 steps + 1.7 ms
    y = plant.advance(plant.advance(x0, (0.1, 0.5), 0.0051), (0.1, 0.5), 0.0086)
    np.testing.assert_allclose(x, fine, rtol=0, atol=1e-7)   # RK4 truncation only
    np.testing.assert_allclose(y, fine, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(plant.advance(x0, (0.1, 0.5), 0.0), x0)
    with pytest.raises(ConfigError):
        plant.advance(x0, (0.1, 0.5), -0.1)
    with pytest.raises(ConfigError):
        plant.advance(x0, (math.nan, 0.5), 0.1)


def test_noise_is_reproducible_per_seed():
    noise = ProcessNoise(ax=0.5, ay=0.5, yaw=0.2)

    def run(seed):
        plant = Plant(RACE_CAR, noise=noise, rng=np.random.default_rng(seed))
        x, out = initial_state(v=20.0), []
        for _ in range(50):
            x = plant.advance(x, (0.02, 0.2), 0.0137)
            out.append(x)
        return np.asarray(out)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3
    clean = Plant(RACE_CAR)
    x = initial_state(v=20.0)
    for _ in range(50):
        x = clean.advance(x, (0.02, 0.2), 0.0137)
    assert np.max(np.abs(a[-1, S.VX:S.DELTA] - x[S.VX:S.DELTA])) > 1e-3
    with pytest.raises(ConfigError):
        Plant(RACE_CAR, noise=noise)
