"""Track geometry: arc length, curvature, widths, wrap, boundaries, immutability."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import TrackError
from dartmpc.track import Track, TrackWarning
from dartmpc.track.spline import arc_length_error


def circle(radius: float, n: int = 200, w: float = 3.0) -> Track:
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    xy = np.c_[radius * np.cos(th), radius * np.sin(th)]
    return Track.from_centerline("circle", xy, w, w, closed=True)


@pytest.mark.parametrize("radius", [12.0, 50.0, 400.0])
def test_circle_curvature_length_heading(radius):
    tr = circle(radius)
    s = np.linspace(0.0, tr.length, 2000, endpoint=False)
    assert tr.length == pytest.approx(2 * np.pi * radius, rel=1e-5)
    np.testing.assert_allclose(tr.curvature(s) * radius, 1.0, rtol=1e-3)
    # counter-clockwise circle starting at (R, 0): heading = angle + pi/2
    ang = np.arctan2(*tr.position(s).T[::-1])
    d = np.angle(np.exp(1j * (tr.heading(s) - ang - np.pi / 2)))
    assert np.abs(d).max() < 1e-3


def test_clockwise_circle_has_negative_curvature():
    th = -np.linspace(0.0, 2 * np.pi, 100, endpoint=False)
    tr = Track.from_centerline("cw", np.c_[30 * np.cos(th), 30 * np.sin(th)], 2.0, 2.0,
                               closed=True)
    assert np.all(tr.curvature(np.linspace(0, tr.length, 50)) < 0)


def test_parameter_is_arc_length():
    tr = circle(20.0, n=37)
    assert arc_length_error(tr._curve) < 1e-6
    s = np.linspace(0.0, tr.length, 5001)
    steps = np.linalg.norm(np.diff(tr.position(s), axis=0), axis=1)
    np.testing.assert_allclose(steps, s[1] - s[0], rtol=1e-5)


def test_wrap_closed_and_open():
    tr = circle(30.0)
    L = tr.length
    np.testing.assert_allclose(tr.wrap([-1.0, L + 2.0, 5.0]), [L - 1.0, 2.0, 5.0])
    assert 0.0 <= tr.wrap(-1e-20) < L and tr.wrap(L) == 0.0
    np.testing.assert_allclose(tr.position(L + 3.0), tr.position(3.0), atol=1e-9)
    xy = np.c_[np.linspace(0, 100, 11), np.zeros(11)]
    road = Track.from_centerline("line", xy, 2.0, 3.0, closed=False)
    assert not road.closed and road.length == pytest.approx(100.0)
    np.testing.assert_allclose(road.wrap([-5.0, 50.0, 130.0]), [0.0, 50.0, 100.0])


def test_widths_interpolate_periodically():
    th = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    xy = np.c_[100 * np.cos(th), 100 * np.sin(th)]
    wl = np.arange(1.0, 9.0)
    tr = Track.from_centerline("w", xy, 5.0, wl, closed=True)
    s_pts, _ = tr.to_frenet(xy)
    np.testing.assert_allclose(tr.width_left(s_pts), wl, atol=1e-6)
    # between the last point and the start the width goes back linearly from 8 to 1
    mid = 0.5 * (s_pts[-1] + tr.length)
    assert tr.width_left(mid) == pytest.approx(4.5, abs=1e-6)
    np.testing.assert_allclose(tr.width_right(np.linspace(0, tr.length, 9)), 5.0)


def test_boundaries_are_at_the_widths():
    tr = circle(50.0, w=4.0)
    left, right = tr.boundaries(ds=2.0)
    assert len(left) == len(right) == int(np.ceil(tr.length / 2.0))
    np.testing.assert_allclose(np.linalg.norm(left, axis=1), 46.0, atol=1e-3)   # inside (left)
    np.testing.assert_allclose(np.linalg.norm(right, axis=1), 54.0, atol=1e-3)


def test_closing_duplicate_point_is_dropped():
    th = np.linspace(0.0, 2 * np.pi, 50)
    xy = np.c_[40 * np.cos(th), 40 * np.sin(th)]
    xy[-1] = xy[0]
    tr = Track.from_centerline("c", xy, 2.0, 2.0, closed=True)
    assert tr.length == pytest.approx(2 * np.pi * 40, rel=1e-4)


def test_track_is_immutable():
    tr = circle(20.0)
    with pytest.raises(AttributeError):
        tr.length = 3.0
    with pytest.raises(ValueError):
        tr._curve.coef[0, 0, 0] = 1.0


def test_fold_warning_names_the_place():
    # an ellipse with a 6 m radius end cap and 8 m inner width folds the left boundary
    th = np.linspace(0.0, 2 * np.pi, 300, endpoint=False)
    xy = np.c_[100 * np.cos(th), 24 * np.sin(th)]      # end radius b^2/a = 5.76 m
    with pytest.warns(TrackWarning, match=r"folds over itself.*near s = \d+ m"):
        Track.from_centerline("ellipse", xy, 3.0, 8.0, closed=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Track.from_centerline("ellipse", xy, 3.0, 4.0, closed=True)


def test_distant_overlap_warning():
    # a figure eight: the centre line crosses itself
    t = np.linspace(0.0, 2 * np.pi, 400, endpoint=False) + np.pi / 400  # no point at the crossing
    xy = np.c_[200 * np.sin(t), 100 * np.sin(2 * t)]
    with pytest.warns(TrackWarning, match="distant parts cross"):
        Track.from_centerline("eight", xy, 5.0, 5.0, closed=True)


def test_a_point_visited_twice_is_refused():
    # the same figure eight with a data point at the crossing, twice (t = 0 and t = pi)
    t = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    xy = np.c_[200 * np.sin(t), 100 * np.sin(2 * t)]
    with pytest.raises(TrackError, match="passes the same point twice"):
        Track.from_centerline("eight", xy, 5.0, 5.0, closed=True)


@pytest.mark.parametrize(("xy", "w", "match"), [
    (np.c_[np.linspace(0, 100, 20), np.zeros(20)], 5.0, "collinear"),
    (np.c_[np.cos(np.arange(60) / 60 * 2 * np.pi), np.sin(np.arange(60) / 60 * 2 * np.pi)],
     5.0, "too short"),
    (1e12 * np.c_[np.cos(np.arange(60) / 60 * 2 * np.pi), np.sin(np.arange(60) / 60 * 2 * np.pi)],
     5.0, "coordinate beyond"),
    (200 * np.c_[np.cos(np.arange(60) / 60 * 2 * np.pi), np.sin(np.arange(60) / 60 * 2 * np.pi)],
     1e6, "width"),
])
def test_degenerate_tracks_are_refused(xy, w, match):
    with pytest.raises(TrackError, match=match):
        Track.from_centerline("bad", xy, w, w, closed=True)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 300))
def test_width_lookup_is_piecewise_linear_in_s(seed, n):
    """The binned width look-up equals plain periodic linear interpolation of the data."""
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    th = th[np.r_[True, np.diff(th) > 1e-3]]
    if len(th) < 4:
        return
    r = 200.0 + 20.0 * np.sin(3 * th)
    wl, wr = rng.uniform(0.5, 8.0, len(th)), rng.uniform(0.5, 8.0, len(th))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = Track.from_centerline("w", np.c_[r * np.cos(th), r * np.sin(th)], wr, wl,
                                   closed=True)
    s = np.r_[rng.uniform(-50.0, tr.length + 50.0, 2000), tr._s_w, np.nextafter(tr._s_w, 0)]
    xp, order = tr._s_w, np.r_[np.arange(len(th)), 0]       # data positions (+ L), m
    np.testing.assert_allclose(tr.width_left(s), np.interp(tr.wrap(s), xp, wl[order]), atol=1e-9)
    np.testing.assert_allclose(tr.width_right(s), np.interp(tr.wrap(s), xp, wr[order]), atol=1e-9)
