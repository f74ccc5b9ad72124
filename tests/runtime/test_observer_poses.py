"""The observer projects a pose once per instant: a cycle and the low-level tick at the same
time reuse it, and the result is the projection's (no stale pose after the car moved)."""

from __future__ import annotations

import numpy as np

from dartmpc.runtime.observe import Observer
from dartmpc.track import load_track


class _Counting:
    """A reference line that counts its projections."""

    def __init__(self, track) -> None:
        self.track, self.calls = track, 0

    def to_frenet(self, xy):
        self.calls += 1
        return self.track.to_frenet(xy)

    def heading(self, s):
        return self.track.heading(s)


def test_same_pose_projected_once_and_a_new_pose_again():
    track = load_track("dart-short")
    ref = _Counting(track)
    obs = Observer(ref)
    xy = track.to_cartesian(np.array([120.0, 121.5]), np.array([0.4, 0.5]))
    st = np.array([xy[0, 0], xy[0, 1], 0.3, 30.0, 0.1, 0.05, 0.01])
    a = obs.observe(1.0, st)
    b = obs.observe(1.0, st.copy())
    assert ref.calls == 1 and (a.s, a.e1, a.e2) == (b.s, b.e1, b.e2)
    st2 = st.copy()
    st2[:2] = xy[1]
    c = obs.observe(1.01, st2)
    assert ref.calls == 2
    s, e = track.to_frenet(xy[1:2])
    assert (c.s, c.e1) == (float(s[0]), float(e[0]))
    for k in range(20):   # the pose memory stays bounded
        st2[0] += 0.1
        obs.observe(1.02 + 0.01 * k, st2)
    assert len(obs._poses) <= 2
