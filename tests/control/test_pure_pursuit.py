"""Pure-pursuit baseline and the controller registry."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dartmpc.control.base import Controller, Observation
from dartmpc.control.controllers.pure_pursuit import PurePursuit, PurePursuitConfig
from dartmpc.control.registry import CONTROLLERS, make_controller
from dartmpc.errors import ConfigError
from dartmpc.planning.velocity import line_speed_profile
from dartmpc.track import Track
from dartmpc.vehicle import RACE_CAR


@pytest.fixture(scope="module")
def straight():
    x = np.linspace(0.0, 500.0, 251)
    return Track.from_centerline("straight", np.stack([x, 0 * x], 1), np.full(251, 6.0),
                                 np.full(251, 6.0), closed=False)


@pytest.fixture(scope="module")
def circle():
    a = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    R = 100.0
    xy = np.stack([R * np.cos(a), R * np.sin(a)], 1)
    return Track.from_centerline("circle", xy, np.full(400, 6.0), np.full(400, 6.0), closed=True)


def _obs(track, s, e, v, psi_offset=0.0, r=0.0, t=0.0):
    x, y = np.asarray(track.to_cartesian(s, e)).reshape(2)
    psi = float(track.heading(s)) + psi_offset
    state = np.array([x, y, psi, v, 0.0, r, 0.0])
    return Observation(t=t, state=state, s=s, e1=e, e2=psi_offset)


def _speed(v):
    return lambda s: np.full(np.shape(s), v)


def test_steers_back_towards_the_line(straight):
    pp = PurePursuit(straight, _speed(20.0), RACE_CAR)
    left = pp.plan(_obs(straight, 100.0, 1.0, 20.0)).u[0, 0]
    right = pp.plan(_obs(straight, 100.0, -1.0, 20.0)).u[0, 0]
    on = pp.plan(_obs(straight, 100.0, 0.0, 20.0)).u[0, 0]
    assert left < 0.0 < right
    assert left == pytest.approx(-right)
    assert on == pytest.approx(0.0, abs=1e-9)


def test_steady_circle_steering_is_the_pure_pursuit_geometry(circle):
    v = 15.0
    cfg = PurePursuitConfig(ld_gain=0.0, ld_min=10.0, k_yaw=0.0)
    pp = PurePursuit(circle, _speed(v), RACE_CAR, cfg)
    obs = _obs(circle, 50.0, 0.0, v)
    delta = pp.plan(obs).u[0, 0]
    # the arc from the rear axle, tangent to the heading, through the target 10 m ahead
    x, y, psi = obs.state[:3]
    rear = np.array([x - RACE_CAR.lr * np.cos(psi), y - RACE_CAR.lr * np.sin(psi)])
    target = np.asarray(circle.position(60.0)).reshape(2)
    d = target - rear
    alpha = np.arctan2(d[1], d[0]) - psi
    kappa = 2.0 * np.sin(alpha) / np.hypot(*d)
    assert delta == pytest.approx(math.atan(RACE_CAR.wheelbase * kappa), rel=1e-9)
    assert kappa == pytest.approx(1.0 / 100.0, rel=0.25)
    # yaw-rate damping adds k_yaw (v kappa - r)
    damped = PurePursuit(circle, _speed(v), RACE_CAR, PurePursuitConfig(
        ld_gain=0.0, ld_min=10.0, k_yaw=0.1)).plan(obs).u[0, 0]
    assert damped == pytest.approx(delta + 0.1 * v * kappa, rel=1e-9)


def test_look_ahead_grows_with_speed(straight):
    pp = PurePursuit(straight, _speed(40.0), RACE_CAR)
    slow = pp.plan(_obs(straight, 100.0, 1.0, 10.0))
    fast = pp.plan(_obs(straight, 100.0, 1.0, 40.0))
    assert fast.info["lookahead_m"] > slow.info["lookahead_m"]
    assert abs(fast.u[0, 0]) < abs(slow.u[0, 0])


def test_speed_control_and_limits(straight):
    pp = PurePursuit(straight, _speed(30.0), RACE_CAR, PurePursuitConfig(brake_max=0.4))
    assert pp.plan(_obs(straight, 100.0, 0.0, 20.0)).u[0, 1] > 0.0
    pp.reset(0)
    assert pp.plan(_obs(straight, 100.0, 0.0, 60.0)).u[0, 1] == pytest.approx(-0.4)
    # cornering at the grip limit leaves no pedal (friction circle)
    a_grip = RACE_CAR.mu * 9.81
    pp.reset(0)
    full = pp.plan(_obs(straight, 100.0, 0.0, 20.0, r=a_grip / 20.0)).u[0, 1]
    assert full == pytest.approx(0.0, abs=1e-9)


def test_integrator_accumulates_over_time(straight):
    pp = PurePursuit(straight, _speed(30.0), RACE_CAR, PurePursuitConfig(kp=0.01, ki=0.1, speed_scale=1.0))
    p0 = pp.plan(_obs(straight, 100.0, 0.0, 29.0, t=0.0)).u[0, 1]
    p1 = pp.plan(_obs(straight, 100.0, 0.0, 29.0, t=1.0)).u[0, 1]
    assert p1 == pytest.approx(p0 + 0.1 * 1.0)


def test_plan_shape_and_protocol(straight):
    pp = PurePursuit(straight, _speed(20.0), RACE_CAR, PurePursuitConfig(hold_s=0.3))
    plan = pp.plan(_obs(straight, 10.0, 0.0, 20.0, t=4.2))
    assert plan.u.shape == (1, 2) and plan.t_start == 4.2 and plan.dt == 0.3
    assert plan.x is None and plan.K is None
    assert pp.compute_bound() == 0.0
    assert isinstance(pp, Controller)


def test_config_validation():
    with pytest.raises(ConfigError, match="bogus"):
        PurePursuitConfig.from_mapping({"bogus": 1})
    with pytest.raises(ConfigError):
        PurePursuitConfig(hold_s=0.0)
    with pytest.raises(ConfigError):
        PurePursuitConfig(brake_max=2.0)


def test_margin_profile_on_a_circle(circle):
    R = 100.0
    line = SimpleNamespace(track=circle, s=np.linspace(0.0, 2 * np.pi * R, 200, endpoint=False),
                           kappa=np.full(200, 1.0 / R), length=2 * np.pi * R)
    speed = line_speed_profile(line, RACE_CAR, grip=0.6, brake=0.3)
    v = speed(np.array([10.0, 300.0]))
    # at the (scaled) lateral limit: v^2 / R = grip mu g
    assert v == pytest.approx(math.sqrt(0.6 * RACE_CAR.mu * 9.81 * R), rel=0.03)


def test_registry(circle):
    R = 100.0
    line = SimpleNamespace(track=circle, s=np.linspace(0.0, 2 * np.pi * R, 200, endpoint=False),
                           kappa=np.full(200, 1.0 / R), length=2 * np.pi * R,
                           speed_at=_speed(10.0), lap_time=1.0)
    kw = {"reference": circle, "racing_line": line, "vehicle": RACE_CAR, "identified": {},
          "compute_delay": "const:0", "actuation_delay": 0.0}
    ctrl = make_controller("pure-pursuit", compensation="none", config={"ld_gain": 0.3}, **kw)
    assert isinstance(ctrl, PurePursuit) and ctrl.config.ld_gain == 0.3
    assert ctrl.speed_at(50.0) == pytest.approx(math.sqrt(0.6 * RACE_CAR.mu * 9.81 * R), rel=0.03)
    full = make_controller("pure-pursuit", compensation="none",
                           config={"grip": 1.0, "brake_max": 1.0}, **kw)
    assert full.speed_at is line.speed_at  # no margin: the racing line's own profile
    assert "pure-pursuit" in CONTROLLERS
    with pytest.raises(ConfigError, match="pure-pursuit"):
        make_controller("nope", compensation="full", **kw)
    with pytest.raises(ConfigError, match="compensation"):
        make_controller("pure-pursuit", compensation="half", **kw)
