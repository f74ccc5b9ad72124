"""Velocity profile under the ggv limits: analytic braking distance, lateral limit, periodicity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError
from dartmpc.planning.raceline import compute_racing_line
from dartmpc.planning.velocity import AccelLimits, G, velocity_profile
from dartmpc.track import load_track
from dartmpc.vehicle.params import RACE_CAR


@pytest.mark.parametrize("c_drag", [0.0, 0.8])
def test_straight_braking_distance_matches_analytic(c_drag):
    lim = AccelLimits(c_drag=c_drag, c_roll=0.0, v_max=80.0)
    s = np.arange(0.0, 1000.0, 0.05)
    v0 = 60.0
    prof = velocity_profile(s, np.zeros_like(s), lim, closed=False, v_start=v0, v_end=0.0)
    # (a0 + k v^2) deceleration with a0 = mu g (brake force >= tyre limit), k = c_drag / m
    a0, k = lim.mu * G, c_drag / lim.m
    d = v0**2 / (2 * a0) if k == 0 else np.log(1 + k * v0**2 / a0) / (2 * k)
    braking = s[-1] - s[np.argmax(prof.vx < v0 - 1e-6)]
    assert braking == pytest.approx(d, rel=2e-3)


@settings(max_examples=20, deadline=None)
@given(radius=st.floats(15.0, 2000.0), c_down=st.floats(0.0, 2.0))
def test_circle_speed_is_the_steady_state_limit(radius, c_down):
    lim = AccelLimits(c_down=c_down)
    length = 2 * np.pi * radius
    s = np.linspace(0.0, length, 400, endpoint=False)
    prof = velocity_profile(s, np.full_like(s, 1 / radius), lim, closed=True, length=length)
    v = lim.corner_speed(1 / radius)
    # at the limit the ellipse leaves no force against drag: the explicit passes lose a little
    # speed every other step (< 1e-2 relative)
    np.testing.assert_allclose(prof.vx, v, rtol=1e-2)
    assert np.all(prof.vx <= v * (1 + 1e-12))
    assert prof.lap_time == pytest.approx(length / v, rel=1e-2)
    assert v**2 / radius <= lim.ay_max(v) * (1 + 1e-9)


@pytest.mark.parametrize("name", ["dart-gp", "dart-short"])
def test_lateral_and_longitudinal_limits_hold_on_a_lap(name):
    lim = AccelLimits.from_vehicle(RACE_CAR)
    line = compute_racing_line(load_track(name), limits=lim)
    ay = line.vx**2 * np.abs(line.kappa)
    assert np.all(ay <= lim.ay_max(line.vx) * (1 + 1e-9))
    assert np.all(line.vx <= lim.v_max + 1e-9)
    # accelerations stay inside [ax_min, ax_max] at the slower end of each step
    v_lo = np.minimum(line.vx, np.roll(line.vx, -1))
    assert np.all(line.ax <= lim.ax_max(v_lo, 0.0) + 0.05)
    assert np.all(line.ax >= lim.ax_min(np.maximum(line.vx, np.roll(line.vx, -1)), 0.0) - 0.05)
    # periodic: the profile wraps without a jump larger than one step allows
    assert abs(line.vx[0] - line.vx[-1]) < 1.0
    t = np.sum(np.diff(np.r_[line.s, line.length]) / (0.5 * (line.vx + np.roll(line.vx, -1))))
    assert line.lap_time == pytest.approx(t)


def test_from_vehicle_takes_the_powertrain():
    lim = AccelLimits.from_vehicle(RACE_CAR)
    assert (lim.m, lim.mu, lim.P_max, lim.c_drag) == (RACE_CAR.m, RACE_CAR.mu, RACE_CAR.P_max,
                                                       RACE_CAR.c_drag)
    # power-limited at speed: a = (P / v - drag - roll) / m
    v = 70.0
    want = (RACE_CAR.P_max / v - RACE_CAR.c_drag * v**2 - RACE_CAR.c_roll) / RACE_CAR.m
    assert float(lim.ax_max(v)) == pytest.approx(want)


def test_bad_inputs_raise():
    with pytest.raises(ConfigError):
        AccelLimits(mu=0.0)
    with pytest.raises(ConfigError):
        velocity_profile([0.0, 1.0], [0.0, 0.0], closed=True)
    with pytest.raises(ConfigError):
        velocity_profile([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], closed=False)


def test_line_speed_profile_is_open_on_dart_road_and_periodic_on_a_circuit():
    """One speed-profile helper for every controller: on the open dart-road it is the open
    profile (not tied to the start, held at the end values) — Plan A's reference included —
    and on a closed circuit periodic in the arc length it is given."""
    from dartmpc.control.controllers.plan_a import PlanAConfig, _speed_reference
    from dartmpc.planning.velocity import line_speed_profile

    road = compute_racing_line(load_track("dart-road"), vehicle=RACE_CAR)
    assert not road.track.closed
    lim = AccelLimits.from_vehicle(RACE_CAR, mu=0.8 * RACE_CAR.mu,
                                   F_brake_max=0.5 * RACE_CAR.F_brake_max)
    v_open = velocity_profile(road.s, road.kappa, lim, closed=False).vx
    speed = line_speed_profile(road, RACE_CAR, grip=0.8, brake=0.5)
    np.testing.assert_array_equal(speed(road.s), v_open)
    end = road.s[-1]
    assert speed(end + 5.0) == v_open[-1] and speed(-3.0) == v_open[0]   # no wrap-around
    # a closed profile on the road would brake for the start at the end: this one does not
    v_closed = velocity_profile(road.s, road.kappa, lim, closed=True, length=end + 1.0).vx
    assert np.max(np.abs(v_closed - v_open)) > 1.0
    plan_a = _speed_reference(road, RACE_CAR, PlanAConfig(grip_scale=0.8, brake_limit=0.5,
                                                          profile_axles=False))
    np.testing.assert_array_equal(plan_a(road.s), v_open)

    gp = compute_racing_line(load_track("dart-short"), vehicle=RACE_CAR)
    ring = line_speed_profile(gp, RACE_CAR, grip=0.8, brake=0.5)
    s = np.linspace(0.0, gp.length, 50, endpoint=False)
    np.testing.assert_allclose(ring(s + gp.length), ring(s), rtol=1e-12)
    v_ring = velocity_profile(gp.s, gp.kappa, lim, closed=True, length=gp.length).vx
    np.testing.assert_array_equal(ring(gp.s), v_ring)
