"""Per-cycle track look-ups (spline tables, binary-search widths) against the plain formulas.

The references below are the straightforward implementations the fast paths replaced:
gathering ``coef[:, k]`` per point and differentiating the cubic, ``cross / |r'|^3`` with
``np.linalg.norm``, and ``np.interp`` of the width data on the wrapped ``s``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.track import Track, builtin_track, builtin_track_names, load_track
from dartmpc.track.spline import UniformCubic


def ref_eval(curve: UniformCubic, s, order: int):
    s = np.asarray(s, dtype=float)
    if curve.closed:
        s = np.mod(s, curve.length)
    k = np.clip(np.floor(s / curve.h).astype(np.intp), 0, curve.n - 1)
    u = (s - k * curve.h)[..., None]
    c0, c1, c2, c3 = curve.coef[:, k]
    out = [((c0 * u + c1) * u + c2) * u + c3, (3.0 * c0 * u + 2.0 * c1) * u + c2,
           6.0 * c0 * u + 2.0 * c1]
    return out[: order + 1]


def ref_curvature(curve: UniformCubic, s):
    _, d1, d2 = ref_eval(curve, s, 2)
    return (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / np.linalg.norm(d1, axis=-1) ** 3


def ref_widths(track: Track, s):
    """(w_left, w_right) by np.interp of the data points (periodic on circuits)."""
    s = np.asarray(s, dtype=float)
    s = np.mod(s, track.length) if track.closed else np.clip(s, 0.0, track.length)
    s = np.where(s >= track.length, 0.0, s) if track.closed else s
    return np.interp(s, track._s_w, track._w_l), np.interp(s, track._s_w, track._w_r)


def assert_lookups_match(track: Track, s) -> None:
    c = track._curve
    scale = max(1.0, float(np.abs(c.coef).max()))
    r, d1, d2 = ref_eval(c, s, 2)
    for got, want in zip(c.eval(s, 2), (r, d1, d2)):
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(track.position(s), r, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(c.tangent(s), d1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(track.heading(s), np.arctan2(d1[..., 1], d1[..., 0]),
                               rtol=0, atol=1e-12)
    kap = track.curvature(s)
    assert kap.shape == np.shape(s)
    np.testing.assert_allclose(kap, ref_curvature(c, s), rtol=1e-12, atol=1e-15)
    wl, wr = ref_widths(track, s)
    np.testing.assert_allclose(track.width_left(s), wl, rtol=0, atol=1e-12)
    np.testing.assert_allclose(track.width_right(s), wr, rtol=0, atol=1e-12)


def probe_points(track: Track, rng: np.random.Generator) -> np.ndarray:
    """Random s over three laps plus the knots, the width data points and their neighbours."""
    L = track.length
    knots = np.arange(track._curve.n + 1) * track._curve.h
    return np.concatenate([rng.uniform(-L, 2.0 * L, 3000), knots, track._s_w,
                           np.nextafter(track._s_w, np.inf), np.nextafter(track._s_w, -np.inf),
                           [0.0, -0.0, -1e-17, L, L - 1e-12, L + 1e-12]])


@pytest.mark.parametrize("name", builtin_track_names())
def test_builtin_lookups_match_the_plain_formulas(name):
    track = builtin_track(name)
    assert_lookups_match(track, probe_points(track, np.random.default_rng(0)))


def test_racing_line_reference_lookups_match():
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.vehicle.params import RACE_CAR

    ref = compute_racing_line(builtin_track("dart-short"), vehicle=RACE_CAR).as_reference()
    rng = np.random.default_rng(1)
    assert_lookups_match(ref, probe_points(ref, rng))
    # the MPC's per-cycle grid: 31 points ahead of a random start, wrapped
    for s0 in rng.uniform(0.0, ref.length, 20):
        assert_lookups_match(ref, ref.wrap(s0 + 1.4 * np.arange(31)))


def test_tum_circuits_lookups_match(shared_data: Path):
    files = sorted((shared_data / "racetrack-database" / "tracks").glob("*.csv"))
    assert len(files) >= 20
    rng = np.random.default_rng(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for f in files:
            track = load_track(f)
            s = probe_points(track, rng)
            assert_lookups_match(track, s[rng.permutation(s.size)[:1500]])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5000.0, 5000.0, allow_nan=False), min_size=1, max_size=40),
       st.sampled_from(builtin_track_names()))
def test_any_s_and_shape(values, name):
    track = builtin_track(name)
    s = np.asarray(values)
    assert_lookups_match(track, s)
    assert_lookups_match(track, s[:, None])          # (n, 1): shapes carry through
    assert_lookups_match(track, np.asarray(values[0]))  # 0-d in, 0-d out


def test_scalar_input_gives_scalar_shaped_output():
    track = builtin_track("dart-short")
    for f in (track.curvature, track.heading, track.width_left, track.width_right, track.wrap):
        assert np.shape(f(12.5)) == ()
    assert np.shape(track.position(12.5)) == (2,)


def test_widths_hit_the_data_exactly_and_open_ends_clip():
    open_road = next(builtin_track(n) for n in builtin_track_names() if not builtin_track(n).closed)
    s_w, w_l = open_road._s_w, open_road._w_l
    np.testing.assert_array_equal(open_road.width_left(s_w), w_l)
    assert open_road.width_left(-10.0) == w_l[0]
    assert open_road.width_left(open_road.length + 10.0) == w_l[-1]
    circuit = builtin_track("dart-short")
    np.testing.assert_array_equal(circuit.width_right(circuit._s_w[:-1]), circuit._w_r[:-1])
    # periodic: one lap later is the same look-up
    s = np.linspace(0.0, circuit.length, 50, endpoint=False)
    np.testing.assert_allclose(circuit.width_left(s + circuit.length), circuit.width_left(s),
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", builtin_track_names())
def test_both_interval_searches_agree_with_searchsorted(name):
    """Small batches use np.searchsorted, large ones the bin table: same data intervals."""
    track = builtin_track(name)
    s = track.wrap(probe_points(track, np.random.default_rng(5)))
    want = np.clip(np.searchsorted(track._s_w, s, side="right") - 1, 0, len(track._s_w) - 2)
    big, _ = track._width_at(s)
    assert s.size > 64
    np.testing.assert_array_equal(big, want)
    small = np.concatenate([track._width_at(chunk)[0] for chunk in np.array_split(s, s.size // 40)])
    np.testing.assert_array_equal(small, want)
    nan = np.full(100, np.nan)
    with np.errstate(invalid="ignore"):          # NaN -> int cast of the bin index
        assert np.isnan(track.width_left(nan)).all() and np.isnan(track.width_left(nan[:3])).all()


@pytest.mark.parametrize("name", ["dart-gp", "dart-short", "dart-road"])
def test_scalar_curvature_is_the_array_paths_to_the_bit(name):
    """Issue 19 (pa3med): ``Track.curvature`` of one float (the obstacle layer's Frenet start
    state) is the array path's number bit for bit, at random points, the knots and the ends;
    and on a circuit ``s % length`` (0 where it rounds to the length) is ``Track.wrap``'s."""
    tr = builtin_track(name)
    rng = np.random.default_rng(3)
    h = float(tr._curve.h)
    pts = np.concatenate([rng.uniform(0.0, tr.length, 400), np.arange(0, tr.length, h)[:200],
                          [0.0, tr.length, np.nextafter(tr.length, 0.0)]])
    if tr.closed:
        pts = np.concatenate([pts, rng.uniform(-tr.length, 3 * tr.length, 200), [-1e-17]])
    for s in pts:
        s = float(s)
        if tr.closed:
            w = s % tr.length
            w = 0.0 if w >= tr.length else w
            assert np.array([w]).tobytes() == np.atleast_1d(tr.wrap(s)).tobytes(), s
        else:
            w = float(tr.wrap(s))
        got = tr.curvature(w)
        want = tr.curvature(np.array([w]))[0]
        assert np.array([got]).tobytes() == np.array([want]).tobytes(), (name, s)
