"""ObstacleLayer: in-range selection, planner reference, rows in the QP layout, tightening,
counters, and Plan A's no-opponent path left untouched."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from dartmpc.control.base import Observation, OpponentObs
from dartmpc.control.traffic.obstacles import ObstacleConfig, ObstacleLayer, default_backend
from dartmpc.errors import ConfigError
from dartmpc.planning.prediction import predict_constant_velocity
from dartmpc.track import load_track

N, DT, M = 30, 0.05, 8


@pytest.fixture(scope="module")
def road():
    return load_track("dart-road")


def _layer(road, **cfg) -> ObstacleLayer:
    return ObstacleLayer(road, lambda s: np.full(np.shape(s), 12.0), ego_length=4.5,
                         ego_width=1.8, N=N, dt=DT, max_rows=M,
                         config=ObstacleConfig(backend="halfplane", **cfg), d_ref=-1.75)


def _state(s=200.0, e1=-1.75, v=12.0):
    x = np.zeros(7)
    x[0], x[4], x[5] = e1, v, s
    return x


def _nominal(x):
    X = np.tile(x, (N + 1, 1))
    X[:, 5] = x[5] + x[4] * DT * np.arange(N + 1)
    return X


class _Tube:
    """A box-shaped Z of half widths w: h_Z(a) = Σ |a_i| w_i."""

    def __init__(self, w):
        self.w = np.asarray(w, float)

    def support(self, dirs):
        return np.abs(np.asarray(dirs, float)) @ self.w


def test_nothing_in_range_returns_none(road):
    layer = _layer(road)
    x = _state()
    far = [OpponentObs(500.0, -1.75, 0.0, 0.0, 4.5, 1.8), OpponentObs(150.0, 0, 0, 0, 4.5, 1.8)]
    assert layer.step(far, 0.0, 0.0, x, _nominal(x)) is None
    assert layer.counters["obstacle_cycles"] == 0


def test_static_obstacle_ahead_gives_evasive_reference_and_rows(road):
    layer = _layer(road)
    x = _state(s=215.0)
    opp = [OpponentObs(250.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    out = layer.step(opp, 0.0, 0.0, x, _nominal(x))
    assert out is not None and out.n_opponents == 1
    assert out.extra_A.shape == (N, M, 7) and out.extra_b.shape == (N, M)
    assert out.e1_ref.shape == (N + 1,) and out.v_ref.shape == (N + 1,)
    # only s and e1 carry coefficients
    assert np.all(out.extra_A[:, :, [1, 2, 3, 4, 6]] == 0.0)
    # the planner leaves the right lane towards the left one
    assert not out.plan.no_free_candidate
    assert out.plan.target_offset > 0.0
    # the region exists, contains the ego or the plan and excludes the inflated obstacle centre
    assert out.region is not None
    assert not out.region.contains([250.0, -1.75])
    # the collision row of step 1 is satisfied by the start (h_0 >= 0 there)
    assert np.any(np.isfinite(out.extra_b[0]))
    assert layer.counters == {"obstacle_cycles": 1, "no_free_candidate_cycles": 0,
                              "region_failures": 0}
    assert layer.snapshot is not None and layer.snapshot.gap == pytest.approx(35.0)


def test_tube_tightens_collision_rows_by_the_row_support(road):
    x = _state(s=225.0)
    opp = [OpponentObs(250.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    X = _nominal(x)
    plain = _layer(road)._collision_rows(
        predict_constant_velocity(
            opp, DT * np.arange(N + 1)), X, None)
    w = np.array([0.05, 0.1, 0.01, 0.05, 0.5, 0.3, 0.01])
    tight = _layer(road)._collision_rows(
        predict_constant_velocity(
            opp, DT * np.arange(N + 1)), X, _Tube(w))
    expect = plain.b - np.abs(plain.A) @ w
    np.testing.assert_allclose(tight.b, expect)
    assert np.all(tight.b < plain.b)


def test_blocked_road_counts_braking_and_region_failure(road):
    layer = _layer(road)
    x = _state(s=240.0, v=12.0)
    wall = [OpponentObs(250.0, e, 0.0, 0.0, 4.5, 2.4) for e in (-2.4, 0.0, 2.4)]
    out = layer.step(wall, 0.0, 0.0, x, _nominal(x))
    assert out is not None
    assert out.plan.no_free_candidate
    assert out.v_ref[-1] < x[4]          # the braking plan slows the reference
    c = layer.counters
    assert c["no_free_candidate_cycles"] == 1
    assert c["region_failures"] == (0 if out.region is not None else 1)


def test_moving_opponents_limit_the_region_rows_to_the_swept_steps(road):
    layer = _layer(road, region_horizon=0.5)  # sweep moving ones
    opp = [OpponentObs(230.0, -1.75, 8.0, 0.0, 4.5, 1.8)]
    pred = predict_constant_velocity(
        opp, DT * np.arange(N + 1))
    assert layer._sweep_steps(pred) == 10
    static = predict_constant_velocity(
        [OpponentObs(230.0, -1.75, 0.0, 0.0, 4.5, 1.8)], DT * np.arange(N + 1))
    assert layer._sweep_steps(static) == N


def test_config_validation():
    with pytest.raises(ConfigError, match="backend"):
        ObstacleConfig(backend="voronoi")
    with pytest.raises(ConfigError, match="unknown obstacles setting"):
        ObstacleConfig.from_mapping({"rnage_ahead": 3})
    with pytest.raises(ConfigError, match="planner"):
        ObstacleConfig.from_mapping({"planner": {"ego_width": 3.0}})
    cfg = ObstacleConfig.from_mapping({"planner": {"lat_durations": [1.0, 2.0]}})
    assert cfg.planner["lat_durations"] == (1.0, 2.0)
    assert default_backend() in ("iris", "halfplane")


def test_plan_a_without_opponents_never_calls_the_layer(monkeypatch):
    from dartmpc.control.controllers.plan_a import PlanAController
    from dartmpc.control.model.dynamics import ControllerParams
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.vehicle import get_vehicle, initial_state
    from dartmpc.vehicle.identify import identify_all

    veh = get_vehicle("passenger-car")
    track = load_track("dart-road")
    line = compute_racing_line(track, vehicle=veh)
    ref = line.as_reference()
    from dataclasses import asdict

    params = ControllerParams.from_identification(asdict(identify_all(veh)))

    class Boom:
        def reset(self):
            pass

        counters: ClassVar[dict] = {}

        def step(self, *a, **k):
            raise AssertionError("layer used without opponents")

    ctl = PlanAController(ref, line.speed_at, params, obstacles=Boom())
    xy = np.asarray(ref.position(50.0)).reshape(2)
    st = initial_state(float(xy[0]), float(xy[1]), float(ref.heading(50.0)), 12.0)
    plan = ctl.plan(Observation(0.0, st, 50.0, 0.0, 0.0))
    assert not plan.info["fallback"]
    # with an opponent the layer is consulted (its error turns into a fallback)
    plan = ctl.solve_from(0.1, ctl.feedback_state(Observation(0.1, st, 50.0, 0.0, 0.0)),
                          opponents=(OpponentObs(80.0, 0.0, 0.0, 0.0, 4.5, 1.8),))
    assert plan.info["fallback_reason"] == "error" and "layer used" in plan.info["status"]


def test_observed_braking_is_extrapolated_to_standstill(road):
    """Two observations 0.1 s apart with vs 12 -> 10.6 m/s (14 m/s²): the prediction brakes
    the opponent to a stop (it stands after 10.6/14 s), constant velocity does not."""
    layer = _layer(road)
    x = _state(s=200.0, v=12.0)
    first = [OpponentObs(215.0, -1.75, 12.0, 0.0, 4.5, 1.8)]
    second = [OpponentObs(216.13, -1.75, 10.6, 0.0, 4.5, 1.8)]
    layer.step(first, 0.0, 0.0, x, _nominal(x))
    t = np.linspace(0.0, 4.0, 41)
    decel = layer._decelerations(second, 0.1)
    assert decel[0] == pytest.approx(14.0, rel=1e-6)
    pred = layer._predict(second, decel, t)
    cv = predict_constant_velocity(second, t)
    stop = 216.13 + 10.6**2 / (2 * 14.0)
    assert pred.s[0, -1] == pytest.approx(stop, abs=1e-6)
    assert pred.vs[0, -1] == 0.0 and cv.s[0, -1] > stop + 30.0
    assert np.all(np.diff(pred.s[0]) >= -1e-12)


def test_small_speed_changes_and_disabled_option_keep_constant_velocity(road):
    layer = _layer(road)
    a = [OpponentObs(215.0, -1.75, 12.0, 0.0, 4.5, 1.8)]
    b = [OpponentObs(216.2, -1.75, 11.9, 0.0, 4.5, 1.8)]   # 1 m/s² < brake_threshold
    layer._decelerations(a, 0.0)
    assert layer._decelerations(b, 0.1)[0] == 0.0
    off = _layer(road, brake_prediction=False)
    off._decelerations(a, 0.0)
    assert off._decelerations([OpponentObs(216.0, -1.75, 5.0, 0.0, 4.5, 1.8)], 0.1)[0] == 0.0
    with pytest.raises(ConfigError):
        ObstacleConfig(max_decel=-1.0)


def test_lateral_velocity_decays_instead_of_drifting_for_the_whole_horizon(road):
    opp = [OpponentObs(230.0, -1.0, 10.0, -1.0, 4.5, 1.8)]
    t = np.linspace(0.0, 5.0, 51)
    pred = _layer(road, lateral_tau=1.0)._predict(opp, np.zeros(1), t)
    assert pred.e[0, 0] == pytest.approx(-1.0)
    assert pred.e[0, -1] == pytest.approx(-1.0 - (1.0 - np.exp(-5.0)), abs=1e-9)
    assert np.all(np.diff(pred.e[0]) < 0) and abs(pred.ve[0, -1]) < 0.01
    held = _layer(road, lateral_tau=0.0)._predict(opp, np.zeros(1), t)
    np.testing.assert_allclose(held.e, predict_constant_velocity(opp, t).e)


def test_planner_clearance_grows_with_the_ego_speed(road):
    layer = _layer(road, pass_margin_time=0.03)
    opp = [OpponentObs(260.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    margins = []
    for v in (12.0, 30.0):
        x = _state(s=200.0, v=v)
        layer.step(opp, 0.0, 0.0, x, _nominal(x))
        margins.append(layer.planner.params.margin_e)
    assert margins[1] - margins[0] == pytest.approx(0.03 * 18.0)


def test_braking_plan_is_steered_beside_the_opponent_ahead(road):
    """No free candidate: the braking plan keeps its speed profile and sidesteps the nearest
    opponent ahead to the side that fits the lane (here: left of an obstacle in the right
    lane), smoothly from the ego's lateral state; escape_duration = 0 brakes in lane."""
    layer = _layer(road, escape_duration=2.0)
    x = _state(s=240.0, e1=-1.75, v=12.0)
    state = layer._frenet_state(x)
    opp = [OpponentObs(252.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    pred = layer._predict(opp, np.zeros(1), layer.planner.t)
    braking = layer.planner._braking_plan(state, 1, 0, -2.4, 2.4)
    esc = layer._escape(braking, state, pred)
    p = layer.planner.params
    clear = 0.5 * (p.ego_width + 1.8) + p.margin_e
    assert esc.target_offset == pytest.approx(-1.75 + clear)
    assert esc.d[0] == pytest.approx(-1.75) and esc.d[-1] == pytest.approx(esc.target_offset)
    assert np.all(np.diff(esc.d) >= -1e-12)
    np.testing.assert_array_equal(esc.s_d, braking.s_d)
    assert np.max(np.abs(esc.d_dd)) < 5.77 * clear / 2.0**2 + 1e-6   # quintic peak
    behind = [OpponentObs(230.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    pred_b = layer._predict(behind, np.zeros(1), layer.planner.t)
    assert layer._escape(braking, state, pred_b) is braking


def test_after_the_pass_the_layer_keeps_a_smooth_return_to_d_ref(road):
    layer = _layer(road)
    x = _state(s=200.0, e1=1.5, v=12.0)
    ahead = [OpponentObs(230.0, -1.75, 0.0, 0.0, 4.5, 1.8)]
    assert layer.step(ahead, 0.0, 0.0, x, _nominal(x)) is not None
    gone = [OpponentObs(150.0, -1.75, 0.0, 0.0, 4.5, 1.8)]     # out of range behind
    out = layer.step(gone, 0.1, 0.1, x, _nominal(x))
    assert out is not None and out.n_opponents == 0 and np.all(np.isinf(out.extra_b))
    assert out.e1_ref[0] == pytest.approx(1.5, abs=0.05)       # no step back to d_ref
    assert np.all(np.diff(out.e1_ref) <= 1e-9) and out.e1_ref[-1] < 1.5
    back = _state(s=210.0, e1=-1.6, v=12.0)
    assert layer.step(gone, 0.2, 0.2, back, _nominal(back)) is None
    assert layer.step(gone, 0.3, 0.3, x, _nominal(x)) is None   # released: not engaged
