"""Friction-ellipse bounds of the axles (vehicle.traction) and the racing line's velocity
profile built on them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError
from dartmpc.planning.velocity import AccelLimits, velocity_profile
from dartmpc.vehicle.params import RACE_CAR
from dartmpc.vehicle.traction import G, TractionLimits

TL = TractionLimits.from_vehicle(RACE_CAR)


def test_straight_line_limits_match_the_axle_load_transfer_by_hand():
    v = RACE_CAR
    L = v.lf + v.lr
    # braking: front carries brake_front_share of F = m a on mu m (g lr + a h) / L, rear the rest
    bf, h, mu = v.brake_front_share, v.h_cg, v.mu
    a_front = mu * G * v.lr / (bf * L - mu * h)
    a_rear = mu * G * v.lf / ((1 - bf) * L + mu * h)
    acc, dec = TL.accel_bounds_ay(0.0)
    assert float(dec) == pytest.approx(min(a_front, a_rear), rel=1e-3)
    # rear drive: F = m a on mu m (g lf + a h) / L
    assert float(acc) == pytest.approx(mu * G * v.lf / (L - mu * h), rel=1e-3)


@settings(max_examples=60, deadline=None)
@given(ay=st.floats(0.0, 20.0), scale=st.floats(0.3, 1.0))
def test_every_axle_stays_inside_its_ellipse_and_the_bounds_shrink_with_ay(ay, scale):
    t = dataclasses.replace(TL, scale=scale)
    acc, dec = (float(x) for x in t.accel_bounds_ay(ay))
    L, m, mu = t.lf + t.lr, t.m, t.scale * t.mu
    if ay >= mu * G:
        assert acc == 0.0 and dec == 0.0               # the corner alone saturates the axles
        return
    fy = m * ay * np.array([t.lr, t.lf]) / L
    for a, share, sign in ((acc, t.drive_front_share, 1.0), (dec, t.brake_front_share, -1.0)):
        fz = m * (G * np.array([t.lr, t.lf]) + np.array([-1.0, 1.0]) * sign * a * t.h_cg) / L
        fx = m * a * np.array([share, 1.0 - share])
        assert np.all(np.hypot(fx, fy) <= mu * np.maximum(fz, 0.0) * (1 + 1e-3) + 1e-6)
    acc2, dec2 = (float(x) for x in t.accel_bounds_ay(ay + 0.5))
    assert acc2 <= acc + 1e-9 and dec2 <= dec + 1e-9
    # tight: 1 % more would leave some axle's ellipse
    for a, share, sign in ((1.01 * acc, t.drive_front_share, 1.0),
                           (1.01 * dec, t.brake_front_share, -1.0)):
        fz = m * (G * np.array([t.lr, t.lf]) + np.array([-1.0, 1.0]) * sign * a * t.h_cg) / L
        fx = m * a * np.array([share, 1.0 - share])
        if a > 1e-6:
            assert np.any(np.hypot(fx, fy) > mu * np.maximum(fz, 0.0))


def test_bounds_on_a_path_use_v_squared_kappa():
    acc, dec = TL.accel_bounds(np.array([20.0, 30.0]), np.array([0.02, -0.01]))
    acc2, dec2 = TL.accel_bounds_ay(np.array([8.0, 9.0]))
    np.testing.assert_allclose(acc, acc2)
    np.testing.assert_allclose(dec, dec2)


def test_invalid_traction_settings_are_config_errors():
    with pytest.raises(ConfigError):
        dataclasses.replace(TL, scale=1.5)
    with pytest.raises(ConfigError):
        dataclasses.replace(TL, brake_front_share=-0.1)


def test_axle_profile_is_slower_than_the_point_mass_and_never_asks_more_than_the_axles():
    s = np.linspace(0.0, 990.0, 100)
    kappa = 0.01 * np.sin(2 * np.pi * s / 1000.0) ** 2
    lim = AccelLimits.from_vehicle(RACE_CAR, axles=True)
    assert lim.axles is not None and AccelLimits.from_vehicle(RACE_CAR).axles is None
    pm = dataclasses.replace(lim, axles=None)
    p_ax = velocity_profile(s, kappa, lim, closed=True, length=1000.0)
    p_pm = velocity_profile(s, kappa, pm, closed=True, length=1000.0)
    assert p_ax.lap_time > p_pm.lap_time
    # the backward (braking) pass: ax_i never below the axles' braking at sample i+1
    v1, k1 = np.roll(p_ax.vx, -1), np.roll(kappa, -1)
    assert np.all(p_ax.ax >= lim.ax_min(v1, k1) - 1e-9)
    assert np.any(p_ax.ax < -1.0)                                   # it does brake


def test_racing_line_profile_stays_inside_every_axles_ellipse_on_a_builtin_circuit():
    """The racing line's profile (the lap-time yardstick) is one the rear-driven car can drive:
    at each sample its acceleration lies within the axles' drive / brake bounds, and it is
    slower than the point-mass profile, which asks the rear axle for drive force the corner
    has already used (by > 1.5 m/s² at the worst exit)."""
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track.builtin import builtin_track

    line = compute_racing_line(builtin_track("dart-short"))
    lim = AccelLimits.from_vehicle(RACE_CAR, axles=True)
    acc, dec = lim.axles.accel_bounds(line.vx, line.kappa)
    # ax is the forward difference to the next sample: compare with the looser of the two ends
    acc_n, dec_n = lim.axles.accel_bounds(np.roll(line.vx, -1), np.roll(line.kappa, -1))
    assert np.all(line.ax <= np.maximum(acc, acc_n) + 0.05)
    resist = (RACE_CAR.c_drag * line.vx**2 + RACE_CAR.c_roll) / RACE_CAR.m   # drag brakes too
    assert np.all(line.ax >= -np.maximum(dec, dec_n) - resist - 0.05)
    pm = velocity_profile(line.s, line.kappa, AccelLimits.from_vehicle(RACE_CAR), closed=True,
                          length=line.length)
    assert 1.005 * pm.lap_time < line.lap_time < 1.03 * pm.lap_time
    # the point mass exceeds the rear axle's drive bound somewhere by far
    ds = np.diff(np.r_[line.s, line.length])
    pm_acc = np.diff(np.r_[pm.vx, pm.vx[0]] ** 2) / (2 * ds)
    pm_demand = pm_acc + (RACE_CAR.c_drag * pm.vx**2 + RACE_CAR.c_roll) / RACE_CAR.m
    assert np.max(pm_demand - lim.axles.accel_bounds(pm.vx, line.kappa)[0]) > 1.5   # m/s²
