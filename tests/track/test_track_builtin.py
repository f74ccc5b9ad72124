"""Built-in tracks: lengths, features, smoothness, caching, CLI listing."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dartmpc.track import DEFAULT_TRACK, builtin_track_names, load_track


def _kappa(tr, ds=0.25):
    s = np.arange(0.0, tr.length, ds)
    return s, tr.curvature(s)


def test_names_and_default():
    assert builtin_track_names() == ["dart-gp", "dart-short", "dart-road"]
    assert DEFAULT_TRACK == "dart-gp"


@pytest.mark.parametrize("name", ["dart-gp", "dart-short", "dart-road"])
def test_no_self_intersection_and_smooth(name):
    from dartmpc.track import builtin
    builtin.builtin_track.cache_clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tr = load_track(name)
    assert tr.boundary_problems() == ""
    _, k = _kappa(tr)
    # continuous curvature: no jump between neighbouring samples 0.25 m apart
    assert np.abs(np.diff(k)).max() < 0.005
    # closed circuits close smoothly: position, heading and curvature match across s = 0
    if tr.closed:
        np.testing.assert_allclose(tr.position(tr.length - 1e-9), tr.position(0.0), atol=1e-6)
        assert abs(tr.curvature(tr.length - 1e-6) - tr.curvature(0.0)) < 1e-6


def test_dart_gp_features():
    tr = load_track("dart-gp")
    assert 3000 < tr.length < 4000
    s, k = _kappa(tr)
    assert 15.0 <= 1 / np.abs(k).max() <= 20.0                  # the hairpin
    assert tr.width_left(0.0) == tr.width_right(0.0) == 6.0
    straight = np.abs(k) < 1e-4
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, straight, 0])))[::2] * 0.25
    assert runs.max() > 700                                     # a long main straight
    # fast sweepers R 150-300 m: long stretches of nearly constant curvature in that band
    sweep = (np.abs(k) > 1 / 300.5) & (np.abs(k) < 1 / 149.5)
    assert sweep.sum() * 0.25 > 150
    # a chicane: a left-right pair of R ~ 35 m corners within 100 m
    tight = np.abs(k) > 1 / 40.0
    sign_changes = np.flatnonzero(np.diff(np.sign(k[tight])) != 0)
    assert any(np.diff(s[tight])[i] < 100 for i in sign_changes)


def test_dart_short_features():
    tr = load_track("dart-short")
    assert 800 < tr.length < 1200 and tr.closed
    _, k = _kappa(tr)
    assert 19.0 <= 1 / np.abs(k).max() <= 40.0
    assert tr.width_left(0.0) + tr.width_right(0.0) == pytest.approx(10.0)


def test_dart_road_features():
    tr = load_track("dart-road")
    assert not tr.closed and 900 < tr.length < 1200
    s, k = _kappa(tr)
    assert np.abs(k[s < 80.0]).max() < 1e-4                    # starts with >= 80 m straight
    assert 60.0 - 0.5 <= 1 / np.abs(k).max() <= 150.0
    assert tr.width_left(300.0) == tr.width_right(300.0) == 3.5


def test_builtin_is_cached():
    assert load_track("dart-gp") is load_track("dart-gp")


def test_cli_tracks_json(cli):
    res = cli("tracks", "--json")
    assert res.code == 0
    rows = res.json()["tracks"]
    assert [r["name"] for r in rows] == builtin_track_names()
    gp = rows[0]
    assert gp["source"] == "builtin" and gp["closed"] is True
    assert gp["length_m"] == pytest.approx(load_track("dart-gp").length, abs=1e-3)
    assert rows[2]["closed"] is False


def test_cli_tracks_human_output_on_stderr(cli):
    res = cli("tracks")
    assert res.code == 0 and res.stdout == "" and "dart-short" in res.stderr
