"""Cartesian <-> Frenet round trips on built-in, synthetic and real tracks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.track import Track, load_track

REAL = ["Spa", "Monza", "Shanghai", "Suzuka", "Norisring"]


def _points_inside(track: Track, rng: np.random.Generator, n: int, s=None):
    """(s, e) inside the track and away from folds (|e| < 0.9 / |kappa| on the inner side)."""
    s = rng.uniform(0.0, track.length, n) if s is None else np.asarray(s, dtype=float)
    u = rng.uniform(-0.99, 0.99, s.shape)
    k = track.curvature(s)
    lim_l = np.minimum(track.width_left(s), np.where(k > 0, 0.9 / np.maximum(k, 1e-12), np.inf))
    lim_r = np.minimum(track.width_right(s), np.where(k < 0, 0.9 / np.maximum(-k, 1e-12), np.inf))
    return s, np.where(u > 0, u * lim_l, u * lim_r)


def _ds(track: Track, a, b):
    d = np.asarray(a) - np.asarray(b)
    return np.abs((d + track.length / 2) % track.length - track.length / 2) if track.closed else np.abs(d)


@pytest.fixture(scope="module")
def real_tracks(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {n: load_track(shared_data / "racetrack-database" / "tracks" / f"{n}.csv")
                for n in REAL}


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(["dart-gp", "dart-short", "dart-road"]),
       seed=st.integers(0, 2**32 - 1))
def test_builtin_round_trip(name, seed):
    tr = load_track(name)
    rng = np.random.default_rng(seed)
    s, e = _points_inside(tr, rng, 500)
    xy = tr.to_cartesian(s, e)
    s2, e2 = tr.to_frenet(xy)
    assert np.abs(tr.to_cartesian(s2, e2) - xy).max() < 1e-3
    # built-ins have no overlapping parts: the Frenet pose itself is recovered
    assert _ds(tr, s2, s).max() < 1e-3 and np.abs(e2 - e).max() < 1e-3


@settings(max_examples=15, deadline=None)
@given(name=st.sampled_from(REAL), seed=st.integers(0, 2**32 - 1))
def test_real_track_round_trip(real_tracks, name, seed):
    tr = real_tracks[name]
    rng = np.random.default_rng(seed)
    s, e = _points_inside(tr, rng, 500)
    xy = tr.to_cartesian(s, e)
    s2, e2 = tr.to_frenet(xy)
    assert np.abs(tr.to_cartesian(s2, e2) - xy).max() < 1e-3
    assert np.all(np.abs(e2) <= np.maximum(tr.width_left(s2), tr.width_right(s2)) + 1e-6)


def test_real_tracks_recover_pose_except_at_the_suzuka_bridge(real_tracks):
    rng = np.random.default_rng(1)
    for name, tr in real_tracks.items():
        s, e = _points_inside(tr, rng, 4000)
        s2, e2 = tr.to_frenet(tr.to_cartesian(s, e))
        wrong = (_ds(tr, s2, s) > 1e-3) | (np.abs(e2 - e) > 1e-3)
        if name == "Suzuka":          # the figure-eight crossing is genuinely ambiguous
            assert wrong.mean() < 0.02
        else:
            assert not wrong.any(), name


@pytest.mark.parametrize("name", ["dart-gp", "dart-short"])
def test_across_start_finish(name):
    tr = load_track(name)
    s = np.r_[np.linspace(tr.length - 3.0, tr.length - 1e-9, 50), np.linspace(0, 3.0, 50)]
    e = np.linspace(-5.0, 4.5, 100)
    s2, e2 = tr.to_frenet(tr.to_cartesian(s, e))
    assert np.all((s2 >= 0) & (s2 < tr.length))
    assert _ds(tr, s2, s).max() < 1e-6 and np.abs(e2 - e).max() < 1e-6


def test_tight_corner_dart_gp_hairpin():
    tr = load_track("dart-gp")
    s = np.arange(0.0, tr.length, 0.5)
    apex = s[np.argmax(tr.curvature(s))]
    s_q = np.linspace(apex - 40.0, apex + 40.0, 400)
    rng = np.random.default_rng(3)
    _, e = _points_inside(tr, rng, 400, s=s_q)
    e = np.clip(e, -5.99, 5.99)
    s2, e2 = tr.to_frenet(tr.to_cartesian(s_q, e))
    assert _ds(tr, s2, s_q).max() < 1e-6 and np.abs(e2 - e).max() < 1e-6


def test_branch_respects_width():
    """Narrow leg next to a wide one: a point in the wide leg, nearer the narrow leg's centre
    line, belongs to the wide leg (its foot on the narrow leg is outside that leg's width)."""
    # stadium: two straights 30 m apart joined by R=15 half circles
    top = np.c_[np.linspace(100, 0, 41)[:-1], np.full(40, 30.0)]
    th = np.linspace(np.pi / 2, 3 * np.pi / 2, 30)[:-1]
    left_cap = np.c_[15 * np.cos(th), 15 + 15 * np.sin(th)]
    bot = np.c_[np.linspace(0, 100, 41)[:-1], np.zeros(40)]
    th2 = np.linspace(-np.pi / 2, np.pi / 2, 30)[:-1]
    right_cap = np.c_[100 + 15 * np.cos(th2), 15 + 15 * np.sin(th2)]
    xy = np.vstack([bot, right_cap, top, left_cap])
    on_bottom = (xy[:, 1] < 1) & (xy[:, 0] > 20) & (xy[:, 0] < 80)
    w_left = np.where(on_bottom, 17.0, 2.0)   # bottom straight is wide towards the top one
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = Track.from_centerline("stadium", xy, 2.0, w_left, closed=True)
    p = np.array([[50.0, 16.5]])           # 13.5 m from the top centre, 16.5 m from the bottom
    s, e = tr.to_frenet(p)
    assert e[0] == pytest.approx(16.5, abs=1e-6)
    np.testing.assert_allclose(tr.position(s)[0], [50.0, 0.0], atol=1e-6)
    assert s[0] == pytest.approx(50.0, abs=0.05)


def test_open_road_ends():
    tr = load_track("dart-road")
    s2, _ = tr.to_frenet(np.array([[-20.0, 0.0], [5.0, 1.0]]))
    assert s2[0] == 0.0 and s2[1] == pytest.approx(5.0, abs=1e-6)


def test_shapes():
    tr = load_track("dart-short")
    s, e = tr.to_frenet(tr.to_cartesian(np.full((3, 4), 10.0), np.zeros((3, 4))))
    assert s.shape == e.shape == (3, 4)
    assert tr.position(5.0).shape == (2,)
    assert tr.to_cartesian([1.0, 2.0], 0.5).shape == (2, 2)


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(["dart-gp", "dart-short"] + REAL),
       where=st.sampled_from(["start", "tightest"]),
       offset=st.floats(-8.0, 8.0), frac=st.floats(-0.99, 0.99))
def test_round_trip_at_start_finish_and_tightest_corner(real_tracks, name, where, offset, frac):
    tr = real_tracks[name] if name in real_tracks else load_track(name)
    grid = np.arange(0.0, tr.length, 0.5)
    s0 = 0.0 if where == "start" else grid[np.argmax(np.abs(tr.curvature(grid)))]
    s = tr.wrap(s0 + offset)
    k = float(tr.curvature(s))
    if frac > 0:
        e = frac * min(float(tr.width_left(s)), 0.9 / k if k > 0 else np.inf)
    else:
        e = frac * min(float(tr.width_right(s)), 0.9 / -k if k < 0 else np.inf)
    xy = tr.to_cartesian(s, e)
    s2, e2 = tr.to_frenet(xy[None])
    assert np.abs(tr.to_cartesian(s2, e2)[0] - xy).max() < 1e-3
    if name != "Suzuka":
        assert _ds(tr, s2[0], s) < 1e-3 and abs(e2[0] - e) < 1e-3


@pytest.mark.slow
def test_all_tum_tracks_round_trip(shared_data):
    rng = np.random.default_rng(7)
    for f in sorted((shared_data / "racetrack-database" / "tracks").glob("*.csv")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = load_track(f)
        s, e = _points_inside(tr, rng, 20_000)
        xy = tr.to_cartesian(s, e)
        s2, e2 = tr.to_frenet(xy)
        assert np.abs(tr.to_cartesian(s2, e2) - xy).max() < 1e-3, f.name
        wrong = (_ds(tr, s2, s) > 1e-3) | (np.abs(e2 - e) > 1e-3)
        assert wrong.mean() < (0.02 if f.stem == "Suzuka" else 1e-9), f.name


@pytest.mark.parametrize("name", ["dart-gp", "dart-road", "Suzuka"])
def test_one_point_equals_the_batch(real_tracks, name):
    """A single point (a measurement) takes the plain-float path; it must give the batch's
    foot point bit for bit, off the track (the other-branch search) and past an open road's
    ends included; and the scalar heading and curvature the array ones."""
    track = real_tracks[name] if name in real_tracks else load_track(name)
    rng = np.random.default_rng(7)
    s = rng.uniform(-30.0, track.length + 30.0, 400)
    e = rng.uniform(-1.6, 1.6, 400) * track.width_left(np.clip(s, 0.0, track.length))
    xy = track.to_cartesian(np.clip(s, 0.0, track.length), e) + rng.normal(0.0, 3.0, (400, 2))
    s_all, e_all = track.to_frenet(xy)
    one = np.array([np.concatenate(track.to_frenet(p[None, :])) for p in xy])
    np.testing.assert_array_equal(one[:, 0], s_all)
    np.testing.assert_array_equal(one[:, 1], e_all)
    assert not np.all(track._inside(s_all, e_all))   # some points did need the other branch
    s_in = rng.uniform(0.0, track.length, 200)
    np.testing.assert_array_equal([track.heading(float(v)) for v in s_in], track.heading(s_in))
    np.testing.assert_array_equal([track.curvature(float(v)) for v in s_in],
                                  track.curvature(s_in))
