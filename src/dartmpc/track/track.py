"""The :class:`Track`: a smooth centre line parameterised by arc length, with widths.

Frames and units: world frame x east, y north (m); ``s`` is arc length along the centre line
(m, in ``[0, length)`` on closed tracks, ``[0, length]`` on open ones); ``e`` is the lateral
offset, positive to the left (m); heading ``psi`` counter-clockwise from +x (rad, in (-pi, pi]);
curvature ``kappa`` positive when the line turns left (1/m).

The centre line is a C2 cubic spline (periodic on circuits) whose parameter is arc length to
~1e-8 relative (see :mod:`dartmpc.track.spline`). Widths are interpolated linearly in ``s``
between the data points (periodically on circuits), so they stay positive. A point's data
interval comes from a binary search for small batches (the MPC's horizon) and from a uniform
bin table plus exact forward steps for large ones (O(1) per point; same intervals).

Cartesian -> Frenet: the nearest of a dense sampling of the centre line (k-d tree) seeds a
vectorised Newton iteration on the spline for the exact foot point (tangential residual < 1e-9
m). A point that lies outside the track with respect to that foot (|e| beyond the width) gets a
second chance: every local distance minimum among its 48 nearest samples is refined and the
nearest foot at which the point is *inside* the track wins (the right branch at hairpins and
where distant parts of a circuit run side by side); if there is none the nearest foot is kept.
"""

from __future__ import annotations

import bisect
import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dartmpc.track.spline import UniformCubic, fit_arc_length_spline
from dartmpc.track.validate import TrackWarning, boundary_crossings, validate_centerline

_NEWTON_TOL = 1e-9   # m, step size at which the foot point counts as converged
_NEWTON_MAX = 20
_BRANCH_K = 48       # samples searched for another branch when the nearest foot is off track
_SEARCH_MAX = 64     # up to this many points np.searchsorted beats the bin table (measured)


class Track:
    """A closed circuit or open road: centre line, widths and Frenet transforms. Immutable."""

    name: str
    closed: bool
    length: float
    source: str

    def __init__(self, name: str, curve: UniformCubic, s_data: NDArray[np.float64],
                 w_right: NDArray[np.float64], w_left: NDArray[np.float64], source: str):
        """Use :meth:`from_centerline` (or :func:`dartmpc.track.load_track`) instead."""
        d = self.__dict__
        d["name"], d["closed"], d["source"] = name, curve.closed, source
        d["length"] = curve.length
        d["_curve"] = curve
        if curve.closed:
            s_data = np.append(s_data, curve.length)
            w_right, w_left = np.append(w_right, w_right[0]), np.append(w_left, w_left[0])
        d["_s_w"], d["_w_r"], d["_w_l"] = s_data, w_right, w_left
        # per data interval: length and width increments (the linear interpolation's terms)
        d["_ds_w"], d["_dw_r"], d["_dw_l"] = np.diff(s_data), np.diff(w_right), np.diff(w_left)
        # bin table for large batches: bin b starts in data interval _w_bins[b] or later (the
        # bin start is taken 1e-9 L early, so rounding of s * _w_scale never skips a point)
        n_bins = int(min(max(curve.length / np.diff(s_data).min(), 1.0), 1e6))
        bin_s = np.arange(n_bins) * (curve.length / n_bins) - 1e-9 * curve.length
        d["_w_bins"] = np.clip(np.searchsorted(s_data, bin_s, side="right") - 1, 0,
                               len(s_data) - 2)
        d["_w_scale"] = n_bins / curve.length
        n = max(int(np.ceil(curve.length / curve.h)), 8)
        s_samp = (np.arange(n) * (curve.length / n) if curve.closed
                  else np.linspace(0.0, curve.length, n + 1))
        d["_s_samp"] = s_samp
        d["_tree"] = cKDTree(self.position(s_samp))
        # the width tables as lists of floats for one point (_frenet_point)
        for key, arr in (("_sw_rows", s_data), ("_dsw_rows", d["_ds_w"]), ("_wl_rows", w_left),
                         ("_dwl_rows", d["_dw_l"]), ("_wr_rows", w_right),
                         ("_dwr_rows", d["_dw_r"])):
            d[key] = arr.tolist()
        for arr in (s_data, w_right, w_left, s_samp, curve.coef, self._ds_w, self._dw_r,
                    self._dw_l, self._w_bins):
            arr.setflags(write=False)

    def __setattr__(self, key, value):
        raise AttributeError(f"Track is immutable (cannot set {key!r})")

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return f"Track({self.name!r}, {kind}, length={self.length:.1f} m, source={self.source!r})"

    @classmethod
    def from_centerline(cls, name: str, xy: ArrayLike, w_right: ArrayLike, w_left: ArrayLike,
                        *, closed: bool, source: str = "") -> Track:
        """Build a track from centre-line points ``xy`` (n, 2) and widths (scalar or (n,)), m.

        Raises :class:`~dartmpc.errors.TrackError` on invalid data and warns
        (:class:`~dartmpc.track.validate.TrackWarning`) when the boundaries self-intersect.
        A closed track may repeat its first point at the end.
        """
        xy, w_r, w_l = validate_centerline(xy, w_right, w_left, closed=closed,
                                           where=source or name)
        curve, s_data = fit_arc_length_spline(xy, closed)
        track = cls(name, curve, s_data, w_r, w_l, source)
        problem = track.boundary_problems()
        if problem:
            warnings.warn(f"track {name!r}: {problem}", TrackWarning, stacklevel=2)
        return track

    # --- geometry along s ---------------------------------------------------------------------
    def wrap(self, s: ArrayLike) -> NDArray[np.float64]:
        """``s mod length`` on closed tracks, ``s`` clipped to ``[0, length]`` on open ones (m)."""
        s = np.asarray(s, dtype=float)
        if not self.closed:
            return np.minimum(np.maximum(s, 0.0), self.length)
        r = np.mod(s, self.length)
        return np.where(r >= self.length, 0.0, r)     # mod of a tiny negative rounds to L

    def position(self, s: ArrayLike) -> NDArray[np.float64]:
        """Centre-line point(s) at ``s``, shape ``s.shape + (2,)`` (m)."""
        return self._curve.eval(s)[0]

    def heading(self, s: ArrayLike) -> NDArray[np.float64]:
        """Centre-line heading psi_ref(s) (rad, in (-pi, pi]); a scalar ``s`` in plain floats
        (:meth:`UniformCubic.point <dartmpc.track.spline.UniformCubic.point>`)."""
        if isinstance(s, (float, int)):
            _, _, dx, dy, _, _ = self._curve.point(s)
            return np.arctan2(dy, dx)
        d = self._curve.tangent(s)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s: ArrayLike) -> NDArray[np.float64]:
        """Signed curvature kappa(s) (1/m, > 0 turning left); a scalar ``s`` in plain floats."""
        if isinstance(s, (float, int)):
            return np.float64(self._curve.curvature_at(s))
        return self._curve.curvature(s)

    def curvature_tables(self) -> tuple[NDArray[np.float64], float]:
        """``(dseg, h)``: the centre line's derivative table (n, 4, 2) — per segment ``3 c0,
        2 c1, c2, 6 c0`` of the cubic in ``u = s - k h`` — and its knot step ``h`` (m), for
        compiled evaluations of :meth:`curvature` (``dartmpc.control.model.kernels``)."""
        return self._curve.derivative_table, float(self._curve.h)

    def spline_tables(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """``(seg, dseg, h)``: the centre line's coefficient table (n, 4, 2) — per segment
        ``c0..c3`` of the cubic in ``u = s - k h`` — its derivative table (as
        :meth:`curvature_tables`) and knot step ``h`` (m), for compiled evaluations of
        :meth:`position` and :meth:`heading`."""
        return self._curve._seg, self._curve.derivative_table, float(self._curve.h)

    def width_tables(self) -> tuple[NDArray[np.float64], ...]:
        """``(s_w, w_l, dw_l, w_r, dw_r, ds_w)``: the width data's arc lengths (m; a closed
        track's end repeated at ``length``), the left / right widths there and their
        increments per data interval, and the intervals' lengths (m), for compiled
        evaluations of :meth:`widths` (``dartmpc.planning.kernels``; read-only)."""
        return self._s_w, self._w_l, self._dw_l, self._w_r, self._dw_r, self._ds_w

    def _width_at(self, s: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """Data interval ``i`` (``s_w[i] <= s < s_w[i + 1]``, ends clipped) and fraction of ``s``."""
        s = self.wrap(s)
        s_w, last = self._s_w, len(self._s_w) - 2
        if s.size <= _SEARCH_MAX:
            i = np.minimum(np.maximum(np.searchsorted(s_w, s, side="right") - 1, 0), last)
        else:
            bins = self._w_bins
            b = np.minimum(np.maximum((s * self._w_scale).astype(np.intp), 0), len(bins) - 1)
            i = bins.take(b)
            while True:
                adv = (i < last) & (s_w.take(i + 1) <= s)
                if not adv.any():
                    break
                i = i + adv
        return i, (s - s_w.take(i)) / self._ds_w.take(i)

    def width_left(self, s: ArrayLike) -> NDArray[np.float64]:
        """Distance from the centre line to the left boundary at ``s`` (m, > 0)."""
        i, f = self._width_at(s)
        return self._w_l.take(i) + f * self._dw_l.take(i)

    def width_right(self, s: ArrayLike) -> NDArray[np.float64]:
        """Distance from the centre line to the right boundary at ``s`` (m, > 0)."""
        i, f = self._width_at(s)
        return self._w_r.take(i) + f * self._dw_r.take(i)

    def widths(self, s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(width_left(s), width_right(s))`` (m) from one interval search."""
        i, f = self._width_at(s)
        return self._w_l.take(i) + f * self._dw_l.take(i), self._w_r.take(i) + f * self._dw_r.take(i)

    def boundaries(self, ds: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Left and right boundary polylines (m, 2), sampled every ~``ds`` m of centre line.

        Closed tracks: the first point is not repeated at the end.
        """
        s = self._boundary_s(ds)
        return self.to_cartesian(s, self.width_left(s)), self.to_cartesian(s, -self.width_right(s))

    def _boundary_s(self, ds: float) -> NDArray[np.float64]:
        n = max(int(np.ceil(self.length / ds)), 4)
        return (np.linspace(0.0, self.length, n, endpoint=False) if self.closed
                else np.linspace(0.0, self.length, n + 1))

    # --- Frenet transforms --------------------------------------------------------------------
    def to_cartesian(self, s: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """World point(s) at arc length ``s`` and left offset ``e`` (m); shape ``(..., 2)``
        (one scalar pair in plain floats, the same arithmetic)."""
        if isinstance(s, (float, int)) and isinstance(e, (float, int)):
            rx, ry, dx, dy, _, _ = self._curve.point(s)
            norm = math.sqrt(dx * dx + dy * dy)
            tx, ty = dx / norm, dy / norm
            return np.array([rx + e * -ty, ry + e * tx])
        s, e = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(e, dtype=float))
        r, d = self._curve.eval(s, 1)
        t = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return r + e[..., None] * np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def _newton(self, p: NDArray[np.float64], s: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Refine foot points ``s`` of points ``p`` (m, 2); return ``(s, e, distance)``.

        A point's ``e`` and distance are taken at its last iterate (step < 1e-9 m).
        """
        h = self._curve.h
        e, dist = np.empty(len(s)), np.empty(len(s))
        active = np.arange(len(s))
        for it in range(_NEWTON_MAX + 1):
            r, d1, d2 = self._curve.eval(s[active], 2)
            diff = p[active] - r
            g = np.einsum("ij,ij->i", diff, d1)
            sp2 = np.einsum("ij,ij->i", d1, d1)
            hess = sp2 - np.einsum("ij,ij->i", diff, d2)
            hess = np.where(hess > 0.1 * sp2, hess, sp2)
            step = np.clip(g / hess, -h, h)
            new = self.wrap(s[active] + step)
            if not self.closed:           # a foot clipped at an end stops there
                step = new - s[active]
            done = (np.abs(step) <= _NEWTON_TOL) | (it == _NEWTON_MAX)
            idx = active[done]
            e[idx] = (d1[done, 0] * diff[done, 1] - d1[done, 1] * diff[done, 0]) / np.sqrt(sp2[done])
            dist[idx] = np.hypot(diff[done, 0], diff[done, 1])
            s[active[~done]] = new[~done]
            active = active[~done]
            if active.size == 0:
                break
        return s, e, dist

    def _frenet_point(self, px: float, py: float) -> tuple[float | None, float]:
        """:meth:`to_frenet` of one finite point (m) in plain floats: the nearest sample, then
        :meth:`_newton`'s iteration step for step; ``(None, nan)`` when the foot lies off the
        track (the vectorised search for another branch decides)."""
        curve, h, closed, L = self._curve, self._curve.h, self.closed, self.length
        _, i = self._tree.query((px, py))
        s = float(self._s_samp[int(i)])
        e = math.nan
        for it in range(_NEWTON_MAX + 1):
            rx, ry, d1x, d1y, d2x, d2y = curve.point(s)
            dx, dy = px - rx, py - ry
            g = dx * d1x + dy * d1y
            sp2 = d1x * d1x + d1y * d1y
            hess = sp2 - (dx * d2x + dy * d2y)
            if not hess > 0.1 * sp2:
                hess = sp2
            step = min(max(g / hess, -h), h)
            if closed:
                new = s + step
                new = new % L
                if new >= L:
                    new = 0.0
            else:
                new = min(max(s + step, 0.0), L)
                step = new - s
            if abs(step) <= _NEWTON_TOL or it == _NEWTON_MAX:
                e = (d1x * dy - d1y * dx) / math.sqrt(sp2)
                break
            s = new
        j, f = self._width_point(s)
        if not (e <= self._wl_rows[j] + f * self._dwl_rows[j] + 1e-9
                and e >= -(self._wr_rows[j] + f * self._dwr_rows[j]) - 1e-9):
            return None, math.nan
        return s, e

    def _width_point(self, s: float) -> tuple[int, float]:
        """:meth:`_width_at` of one ``s`` (m): data interval and fraction, plain floats."""
        if self.closed:
            s = s % self.length
            if s >= self.length:
                s = 0.0
        else:
            s = min(max(s, 0.0), self.length)
        sw = self._sw_rows
        i = min(max(bisect.bisect_right(sw, s) - 1, 0), len(sw) - 2)
        return i, (s - sw[i]) / self._dsw_rows[i]

    def _inside(self, s: NDArray[np.float64], e: NDArray[np.float64]) -> NDArray[np.bool_]:
        i, f = self._width_at(s)
        w_l = self._w_l.take(i) + f * self._dw_l.take(i)
        w_r = self._w_r.take(i) + f * self._dw_r.take(i)
        return (e <= w_l + 1e-9) & (e >= -w_r - 1e-9)

    def to_frenet(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Frenet coordinates ``(s, e)`` (m) of world points ``xy`` (..., 2), vectorised.

        ``s`` is the foot point (wrapped), ``e`` the signed left offset. On open tracks points
        beyond an end get the end as foot point and ``e`` relative to the end's tangent.
        """
        p = np.asarray(xy, dtype=float)
        shape = p.shape[:-1]
        p = p.reshape(-1, 2)
        if p.shape[0] == 1:   # one point (a measurement): the same iteration in plain floats
            px, py = float(p[0, 0]), float(p[0, 1])
            if math.isfinite(px) and math.isfinite(py):
                s1, e1 = self._frenet_point(px, py)
                if s1 is not None:
                    return np.full(shape, s1), np.full(shape, e1)
        _, i = self._tree.query(p)
        s, e, _ = self._newton(p, self._s_samp[i].copy())
        off = np.flatnonzero(~self._inside(s, e))
        if off.size:
            s[off], e[off] = self._other_branch(p[off], s[off], e[off])
        return s.reshape(shape), e.reshape(shape)

    def _other_branch(self, p: NDArray[np.float64], s: NDArray[np.float64],
                      e: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Best foot among local distance minima of the nearest samples (see module doc)."""
        m, n = len(p), len(self._s_samp)
        k = min(_BRANCH_K, n)
        dist, idx = self._tree.query(p, k=k)
        dist, idx = dist.reshape(m, k), idx.reshape(m, k)
        pts = self._tree.data
        if self.closed:
            prev, nxt = (idx - 1) % n, (idx + 1) % n
        else:
            prev, nxt = np.maximum(idx - 1, 0), np.minimum(idx + 1, n - 1)
        d_prev = np.linalg.norm(pts[prev] - p[:, None, :], axis=-1)
        d_next = np.linalg.norm(pts[nxt] - p[:, None, :], axis=-1)
        seed = (dist <= d_prev) & (dist <= d_next)
        seed[:, 0] = False          # the nearest sample was refined already
        rows, cols = np.nonzero(seed)
        if rows.size == 0:
            return s, e
        cs, ce, cd = self._newton(p[rows], self._s_samp[idx[rows, cols]].copy())
        score = np.where(self._inside(cs, ce), cd, np.inf)
        order = np.lexsort((score, rows))
        first = order[np.unique(rows[order], return_index=True)[1]]
        first = first[np.isfinite(score[first])]
        s, e = s.copy(), e.copy()
        s[rows[first]], e[rows[first]] = cs[first], ce[first]
        return s, e

    # --- checks -------------------------------------------------------------------------------
    def boundary_problems(self, ds: float = 0.5) -> str:
        """Describe where the boundaries self-intersect ('' when they do not).

        Local folds: the inner width reaches the corner radius (``kappa * w >= 1``) or the
        boundary polylines cross near one place; distant overlaps: boundaries of parts of the
        track far apart along ``s`` cross (overlapping layout or a figure-eight bridge).
        """
        s = self._boundary_s(ds)
        k, wl, wr = self.curvature(s), self.width_left(s), self.width_right(s)
        ratio = np.maximum(k * wl, -k * wr)      # inner width / corner radius
        fold = ratio >= 1.0
        local, distant = [float(x) for x in s[fold]], []
        left, right = self.to_cartesian(s, wl), self.to_cartesian(s, -wr)
        span = 4.0 * float(max(wl.max(), wr.max()))
        for a, b in boundary_crossings(s, left, right, self.closed):
            gap = abs(a - b)
            if self.closed:
                gap = min(gap, self.length - gap)
            (local.append(a) if gap < span else distant.append((min(a, b), max(a, b))))
        parts = []
        if local:
            worst = f"up to {ratio.max():.2f}x" if fold.any() else "near"
            parts.append(f"boundary folds over itself (inner width {worst} the corner radius) "
                         "near s = " + _fmt_places(local))
        if distant:
            parts.append("boundaries of distant parts cross near s = "
                         + _fmt_places([a for a, _ in distant], [b for _, b in distant]))
        return "; ".join(parts)


def lane_widths(road: Any, s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(width_left(s), width_right(s))`` (m, float arrays) of any road with the two methods;
    a :class:`Track` answers both from one interval search (:meth:`Track.widths`)."""
    both = getattr(road, "widths", None)
    wl, wr = both(s) if both is not None else (road.width_left(s), road.width_right(s))
    return np.asarray(wl, dtype=float), np.asarray(wr, dtype=float)


def _fmt_places(s: list[float], other: list[float] | None = None, limit: int = 6) -> str:
    """Cluster positions within 25 m and format them as '120 m, 980 m (+2 more)'."""
    order = np.argsort(s)
    groups: list[list[int]] = []
    for i in order:
        if groups and s[i] - s[groups[-1][-1]] < 25.0:
            groups[-1].append(i)
        else:
            groups.append([i])
    texts = []
    for g in groups[:limit]:
        txt = f"{s[g[0]]:.0f} m"
        if other is not None:
            txt += f" / {other[g[0]]:.0f} m"
        texts.append(txt)
    more = f" (+{len(groups) - limit} more)" if len(groups) > limit else ""
    return ", ".join(texts) + more
