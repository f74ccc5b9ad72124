"""A warm-started, plain-float Frenet projector for the simulator's per-tick bookkeeping.

The simulator needs the centre-line arc length of the ego every low-level tick (lap progress,
off-track abort). Calling the vectorised ``Track.to_frenet`` on a single point each tick costs
numpy overhead; this projector samples the track once as a polyline (``ds`` m spacing) and
searches a small window around the previous match. Metrics are *not* computed with it: they
use ``Track.to_frenet`` on the whole logged trajectory at the end of a run.
"""

from __future__ import annotations

import math

import numpy as np


class LocalProjector:
    """Project world points (m) onto a track polyline: (s, e, width_left, width_right)."""

    def __init__(self, track, ds: float = 1.0) -> None:
        n = max(16, math.ceil(track.length / ds))
        s = np.linspace(0.0, track.length, n + 1)
        sq = np.asarray(track.wrap(s)) if track.closed else s  # closed: last point = first
        xy = np.asarray(track.position(sq), dtype=float)
        self.closed = bool(track.closed)
        self.length = float(track.length)
        self._s = s.tolist()
        self._x = xy[:, 0].tolist()
        self._y = xy[:, 1].tolist()
        self._wl = np.asarray(track.width_left(sq), dtype=float).tolist()
        self._wr = np.asarray(track.width_right(sq), dtype=float).tolist()
        self._xy = xy
        self._n = n  # number of segments
        self._i = 0

    def _segment(self, i: int, px: float, py: float) -> tuple[float, float, float]:
        """(squared distance, t in [0, 1], signed cross) of point to segment i."""
        x0, y0, x1, y1 = self._x[i], self._y[i], self._x[i + 1], self._y[i + 1]
        dx, dy = x1 - x0, y1 - y0
        den = dx * dx + dy * dy
        t = ((px - x0) * dx + (py - y0) * dy) / den if den > 0.0 else 0.0
        t = 0.0 if t < 0.0 else (min(t, 1.0))
        qx, qy = px - (x0 + t * dx), py - (y0 + t * dy)
        return qx * qx + qy * qy, t, dx * (py - y0) - dy * (px - x0)

    def _best_in(self, lo: int, hi: int, px: float, py: float) -> tuple[float, int, float, float]:
        best = (math.inf, 0, 0.0, 0.0)
        n = self._n
        for j in range(lo, hi):
            i = j % n if self.closed else min(max(j, 0), n - 1)
            d, t, c = self._segment(i, px, py)
            if d < best[0]:
                best = (d, i, t, c)
        return best

    def project(self, px: float, py: float) -> tuple[float, float, float, float]:
        """(s, e, width_left, width_right) of the point (px, py): s in [0, L), e + left.

        Searches segments [i - 2, i + 6) around the previous match (a car moves < 1 m per
        tick); a match on the window's edge, or farther than 20 m, triggers a global search.
        """
        lo, hi = self._i - 2, self._i + 6
        d, i, t, c = self._best_in(lo, hi, px, py)
        n = self._n
        edge = (i == lo % n or i == (hi - 1) % n) if self.closed else i in (max(lo, 0), min(hi - 1, n - 1))
        if (edge and t in (0.0, 1.0)) or d > 400.0:
            dd = np.hypot(self._xy[:-1, 0] - px, self._xy[:-1, 1] - py)
            k = int(np.argmin(dd))
            d, i, t, c = self._best_in(k - 3, k + 3, px, py)
        self._i = i
        s = self._s[i] + t * (self._s[i + 1] - self._s[i])
        if self.closed and s >= self.length:
            s -= self.length
        e = math.copysign(math.sqrt(d), c)
        wl = self._wl[i] + t * (self._wl[i + 1] - self._wl[i])
        wr = self._wr[i] + t * (self._wr[i + 1] - self._wr[i])
        return s, e, wl, wr
