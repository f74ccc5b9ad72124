"""Convex free regions: seed inside, obstacles excluded, lane window respected — both backends."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError, SolverError
from dartmpc.planning import region as region_mod
from dartmpc.planning.prediction import predict_constant_velocity
from dartmpc.planning.region import (
    Box,
    LaneBounds,
    convex_region,
    opponent_boxes,
    polygon_area,
    polygon_vertices,
)

try:
    import pydrake.geometry.optimization  # noqa: F401

    BACKENDS: tuple[str, ...] = ("halfplane", "iris")
except ImportError:  # the iris extra is not installed: the built-in backend is still tested
    BACKENDS = ("halfplane",)
INFLATE = (2.5, 1.2)


def separated(A, b, center, box: Box, tol=1e-4) -> bool:
    """Separating-axis test: the polygon {A z <= b} and the box have disjoint interiors."""
    P = polygon_vertices(A, b, center)
    V = box.vertices()
    axes = np.vstack([A, [[1.0, 0.0], [0.0, 1.0]]])
    for a in axes:
        p, v = P @ a, V @ a
        if p.max() <= v.min() + tol or v.max() <= p.min() + tol:
            return True
    return False


def check_region(reg, seed, boxes, lane, window):
    A, b = reg
    assert reg.contains(reg.seed)
    assert np.all(A @ reg.seed < b)  # strictly inside
    for box in boxes:
        assert separated(A, b, reg.seed, box.inflated(*INFLATE)), box
    V = reg.vertices()
    assert np.all(V[:, 0] >= seed[0] - window[0] - 1e-6)
    assert np.all(V[:, 0] <= seed[0] + window[1] + 1e-6)
    # within the pulled-in lane: dense points along the boundary
    P = np.vstack([V[i] + np.linspace(0, 1, 50)[:, None] * (V[(i + 1) % len(V)] - V[i])
                   for i in range(len(V))])
    left, right = lane.at(P[:, 0])
    assert np.all(P[:, 1] <= left - INFLATE[1] + 1e-4)  # IRIS solves to ~1e-5 m
    assert np.all(P[:, 1] >= right + INFLATE[1] - 1e-4)


@st.composite
def scenes(draw):
    s = np.arange(0.0, 81.0, 8.0)
    left = np.array(draw(st.lists(st.floats(4.0, 7.0), min_size=s.size, max_size=s.size)))
    right = -np.array(draw(st.lists(st.floats(4.0, 7.0), min_size=s.size, max_size=s.size)))
    lane = LaneBounds(s, left, right)
    n = draw(st.integers(0, 3))
    boxes = [Box.around(draw(st.floats(15.0, 60.0)), draw(st.floats(-4.0, 4.0)), 4.6, 2.0)
             for _ in range(n)]
    seed = np.array([draw(st.floats(10.0, 20.0)), draw(st.floats(-2.5, 2.5))])
    return lane, boxes, seed


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=scenes())
def test_both_backends_satisfy_region_properties(scene):
    lane, boxes, seed = scene
    assume(not any(b.inflated(*INFLATE).contains(seed, tol=-1e-3) for b in boxes))
    window = (10.0, 40.0)
    areas = {}
    for backend in BACKENDS:
        reg = convex_region(seed, boxes, lane, backend=backend, inflate=INFLATE, window=window)
        assert reg.backend == backend
        check_region(reg, seed, boxes, lane, window)
        areas[backend] = reg.area
    assert min(areas.values()) > 0.0


def test_uniform_lane_without_obstacles_is_the_window_box():
    lane = LaneBounds.uniform(-100.0, 100.0, 5.0, -4.0)
    for backend in BACKENDS:
        reg = convex_region([0.0, 0.0], [], lane, backend=backend, inflate=(2.0, 1.0),
                            window=(10.0, 30.0))
        assert len(reg.b) == 4
        assert reg.area == pytest.approx(40.0 * 7.0, rel=1e-6)


def test_obstacle_ahead_cuts_the_region_before_it():
    lane = LaneBounds.uniform(-100.0, 100.0, 4.0, -4.0)
    box = Box.around(30.0, 0.0, 4.6, 2.0)
    reg = convex_region([0.0, 0.0], [box], lane, backend="halfplane", inflate=INFLATE)
    # directly behind the obstacle: the separating line is s <= rear of the inflated box
    assert reg.contains([30.0 - 2.3 - 2.5 - 0.01, 0.0])
    assert not reg.contains([30.0 - 2.3 - 2.5 + 0.01, 0.0])


def test_seed_inside_obstacle_moves_to_free_path_point():
    lane = LaneBounds.uniform(-100.0, 100.0, 5.0, -5.0)
    box = Box.around(2.0, 0.0, 4.6, 2.0)
    path = np.column_stack([np.linspace(0, 30, 31), np.linspace(0, 3.0, 31)])
    for backend in BACKENDS:
        reg = convex_region([0.0, 0.0], [box], lane, backend=backend, inflate=INFLATE,
                            path_se=path)
        assert not box.inflated(*INFLATE).contains(reg.seed)
        assert any(np.allclose(reg.seed, p) for p in path)
        assert separated(*reg, reg.seed, box.inflated(*INFLATE))
    with pytest.raises(SolverError):
        convex_region([0.0, 0.0], [box], lane, inflate=INFLATE)


def test_closed_track_obstacle_across_the_start_line():
    lane = LaneBounds.uniform(900.0, 1100.0, 5.0, -5.0)  # unwrapped around the ego
    box = Box.around(15.0, 0.0, 4.6, 2.0)  # wrapped s of an obstacle 25 m ahead
    reg = convex_region([990.0, 0.0], [box], lane, backend="halfplane", inflate=INFLATE,
                        track_length=1000.0)
    assert not reg.contains([1015.0, 0.0])
    assert reg.contains([1015.0 - 2.3 - 2.5 - 0.1, 0.0])


def test_opponent_boxes_bound_the_swept_footprint():
    class Obs:
        s, e, vs, ve, length, width = 995.0, 1.0, 10.0, 0.5, 4.0, 2.0

    pred = predict_constant_velocity([Obs()], np.arange(0, 1.01, 0.5), track_length=1000.0)
    (box,) = opponent_boxes(pred, slice(None))
    assert box.s_min == pytest.approx(993.0) and box.s_max == pytest.approx(1007.0)
    assert box.e_min == pytest.approx(0.0) and box.e_max == pytest.approx(2.5)


def test_missing_pydrake_falls_back_with_one_notice(monkeypatch):
    monkeypatch.setitem(sys.modules, "pydrake.geometry.optimization", None)
    monkeypatch.setattr(region_mod, "_warned_no_pydrake", False)
    lane = LaneBounds.uniform(-100.0, 100.0, 5.0, -5.0)
    box = Box.around(30.0, 2.0, 4.6, 2.0)
    with pytest.warns(RuntimeWarning, match="halfplane"):
        reg = convex_region([0.0, 0.0], [box], lane, backend="iris", inflate=INFLATE)
    assert reg.backend == "halfplane"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert convex_region([0.0, 0.0], [box], lane, backend="iris").backend == "halfplane"


def test_bad_input_is_rejected():
    lane = LaneBounds.uniform(-10.0, 10.0, 2.0, -2.0)
    with pytest.raises(ConfigError):
        convex_region([0.0, 0.0], [], lane, backend="nope")
    with pytest.raises(ConfigError):
        LaneBounds(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([2.0, 0.0]))
    with pytest.raises(SolverError):
        convex_region([0.0, 0.0], [], lane, inflate=(1.0, 2.5))
    with pytest.raises(ConfigError):
        convex_region([0.0, 0.0], [], lane, backend="halfplane", contain_se=[np.nan, 0.0])
    assert polygon_area(np.zeros((2, 2))) == 0.0


# static-obstacle (dart-road, Plan A, compensation "computation", seed 0), cycle t = 15.68 s:
# the region is seeded 0.5 s ahead on the plan, beside the parked car's inflated corner, while
# the ego is still behind it, half-way out of its lane
SO_LANE = LaneBounds.uniform(228.58, 260.43, 3.5, -3.5)
SO_CAR = Box.around(250.0, -1.75, 4.5, 1.8)
SO_INFLATE = (2.978, 1.138)
SO_WINDOW = (5.0, 26.85)
SO_SEED = np.array([237.314, 0.366])
SO_EGO = np.array([233.581, -0.437])


def test_halfplane_region_seeded_ahead_keeps_the_ego_and_the_road_to_the_obstacle():
    kw = {"backend": "halfplane", "inflate": SO_INFLATE, "window": SO_WINDOW}
    reg = convex_region(SO_SEED, [SO_CAR], SO_LANE, contain_se=SO_EGO, **kw)
    assert reg.contains(SO_EGO) and reg.contains(SO_SEED)
    car = SO_CAR.inflated(*SO_INFLATE)
    assert separated(*reg, reg.seed, car)
    # the whole (pulled-in) road from behind the ego up to the inflated car's rear; the strip
    # beside the car alone (0.29 <= e1, the larger polygon) left the ego 0.72 m outside
    left, right = 3.5 - SO_INFLATE[1], -3.5 + SO_INFLATE[1]
    for s in (SO_EGO[0] - 1.0, SO_SEED[0], car.s_min - 0.05):
        assert reg.contains([s, left - 0.01]) and reg.contains([s, right + 0.01])
    if "iris" in BACKENDS:  # the region pydrake's IRIS grows from the same seed
        iris = convex_region(SO_SEED, [SO_CAR], SO_LANE, **{**kw, "backend": "iris"})
        assert iris.contains(SO_EGO)
        assert reg.area == pytest.approx(iris.area, rel=1e-3)


def test_halfplane_contain_point_is_kept_off_axis_with_a_diagonal_cut():
    # ego behind the car in its lane, seed beside the car: no edge of the box keeps both, the
    # line through the corner closest to the ego-seed segment does
    lane = LaneBounds.uniform(-100.0, 100.0, 5.0, -5.0)
    box = Box.around(30.0, -2.0, 4.6, 2.0)
    seed, ego = np.array([30.0, 1.5]), np.array([15.0, -2.0])
    reg = convex_region(seed, [box], lane, backend="halfplane", inflate=INFLATE,
                        window=(20.0, 30.0), contain_se=ego)
    assert reg.contains(ego) and reg.contains(seed)
    assert separated(*reg, reg.seed, box.inflated(*INFLATE))
    assert not convex_region(seed, [box], lane, backend="halfplane", inflate=INFLATE,
                             window=(20.0, 30.0)).contains(ego)


def _segment_clear(p, q, boxes, lane, window_lo, window_hi, margin=0.05):
    z = p + np.linspace(0.0, 1.0, 801)[:, None] * (q - p)
    if z[:, 0].min() <= window_lo + margin or z[:, 0].max() >= window_hi - margin:
        return False
    left, right = lane.at(z[:, 0])
    if np.any(z[:, 1] >= left - INFLATE[1] - margin) or np.any(
            z[:, 1] <= right + INFLATE[1] + margin):
        return False
    return not any(b.inflated(INFLATE[0] + margin, INFLATE[1] + margin).contains(zi, tol=0.0)
                   for b in boxes for zi in z)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=scenes(), back=st.floats(0.5, 8.0), lat=st.floats(-2.5, 2.5))
def test_halfplane_with_contain_point_keeps_region_properties(scene, back, lat):
    lane, boxes, seed = scene
    assume(not any(b.inflated(*INFLATE).contains(seed, tol=-1e-3) for b in boxes))
    window = (10.0, 40.0)
    ego = np.array([seed[0] - back, lat])
    reg = convex_region(seed, boxes, lane, backend="halfplane", inflate=INFLATE,
                        window=window, contain_se=ego)
    check_region(reg, seed, boxes, lane, window)
    if _segment_clear(seed, ego, boxes, lane, seed[0] - window[0], seed[0] + window[1]):
        assert reg.contains(ego)
