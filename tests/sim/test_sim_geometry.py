"""Footprint boxes: corners, separating-axis overlap and exact box-box distance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.sim.geometry import box_corners, box_corners_array, box_distance, boxes_overlap


def test_corners_of_axis_aligned_box():
    c = box_corners(1.0, 2.0, 0.0, 4.0, 2.0)
    assert np.allclose(c, [(3.0, 3.0), (-1.0, 3.0), (-1.0, 1.0), (3.0, 1.0)])
    arr = box_corners_array(np.array([1.0]), np.array([2.0]), np.array([0.0]), 4.0, 2.0)
    assert np.allclose(arr[0], c)


def test_gap_between_axis_aligned_boxes_is_exact():
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    b = box_corners(5.0, 0.0, 0.0, 4.0, 2.0)  # fronts 1 m apart
    assert not boxes_overlap(a, b)
    assert box_distance(a, b) == 1.0
    c = box_corners(7.0, 5.0, 0.0, 4.0, 2.0)  # corner to corner: dx = 3, dy = 3
    assert math.isclose(box_distance(a, c), math.hypot(3.0, 3.0))


def test_overlap_and_touching():
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    assert boxes_overlap(a, box_corners(3.9, 0.0, 0.3, 4.0, 2.0))
    assert box_distance(a, box_corners(3.9, 0.0, 0.3, 4.0, 2.0)) == 0.0
    assert boxes_overlap(a, box_corners(4.0, 0.0, 0.0, 4.0, 2.0))  # touching fronts


def test_rotated_box_separated_only_on_its_own_axis():
    # a diamond near a box corner: the axis-aligned projections overlap, the diamond's own
    # axes separate them -> SAT must test both boxes' axes
    a = box_corners(0.0, 0.0, 0.0, 2.0, 2.0)
    b = box_corners(1.9, 1.9, math.pi / 4, 2.0, 2.0)
    assert not boxes_overlap(a, b)
    # distance from corner (1, 1) of a to the diamond's near edge
    assert math.isclose(box_distance(a, b), math.hypot(0.9, 0.9) - 1.0, rel_tol=1e-12)


def _sampled_distance(a, b, n=200):
    def pts(c):
        out = []
        for i in range(4):
            p, q = np.array(c[i]), np.array(c[(i + 1) % 4])
            out.append(p + np.linspace(0, 1, n)[:, None] * (q - p))
        return np.concatenate(out)

    pa, pb = pts(a), pts(b)
    return float(np.min(np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1])))


pose = st.tuples(st.floats(-8, 8), st.floats(-8, 8), st.floats(-math.pi, math.pi),
                 st.floats(0.5, 5.0), st.floats(0.5, 3.0))


@settings(max_examples=60, deadline=None)
@given(pose, pose)
def test_distance_matches_dense_sampling(p, q):
    a, b = box_corners(*p), box_corners(*q)
    d = box_distance(a, b)
    assert d == box_distance(b, a)
    if d > 0.0:
        assert not boxes_overlap(a, b)
        # sampled boundary distance is an upper bound within the sampling resolution
        ds = _sampled_distance(a, b)
        assert d <= ds + 1e-12
        assert ds - d < 0.05
    else:
        assert boxes_overlap(a, b)
