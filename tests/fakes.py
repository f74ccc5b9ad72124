"""Small Track-like fakes shared by several test modules (import: ``from fakes import ...``;
``tests/`` is on ``sys.path`` through pytest's rootdir conftest)."""

from __future__ import annotations

import numpy as np


class StraightReference:
    """A straight closed reference along +x (Track-like): s = x, e = y, lanes 5 m each side."""

    length, closed = 1.0e4, True

    def wrap(self, s):
        return np.mod(s, self.length)

    def to_frenet(self, xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy[:, 0], xy[:, 1]

    def heading(self, s):
        return np.zeros(np.shape(s))

    curvature = heading

    def width_left(self, s):
        return np.full(np.shape(s), 5.0)

    width_right = width_left
