"""The warm-started per-tick projector agrees with Track.to_frenet."""

from __future__ import annotations

import numpy as np

from dartmpc.sim.frenet import LocalProjector
from dartmpc.track import load_track


def test_projector_follows_a_path_and_matches_the_track():
    track = load_track("dart-short")
    proj = LocalProjector(track)
    s_true = np.arange(0.0, 2.2 * track.length, 0.7) % track.length  # > 2 laps, wraps
    e_true = 3.0 * np.sin(s_true / 37.0)
    xy = track.to_cartesian(s_true, e_true)
    got = np.array([proj.project(float(x), float(y)) for x, y in xy])
    ds = (got[:, 0] - s_true + 0.5 * track.length) % track.length - 0.5 * track.length
    assert np.max(np.abs(ds)) < 0.1  # polyline normals: <= e * kappa * ds / 2
    assert np.max(np.abs(got[:, 1] - e_true)) < 0.01
    assert np.allclose(got[:, 2], track.width_left(s_true), atol=0.01)
    # a jump across the track (a reset) is found by the global search
    far = track.to_cartesian(np.array([track.length / 2]), np.array([0.0]))[0]
    assert abs(proj.project(float(far[0]), float(far[1]))[0] - track.length / 2) < 0.05
