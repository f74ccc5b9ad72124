"""Arc-length parameterised planar cubic splines on a uniform knot grid.

A centre line given as points (m, world frame) is first interpolated with a cubic spline on the
chord-length parameter (periodic for closed curves, not-a-knot for open ones). That spline is
then resampled at equal *true* arc-length steps ``h`` (arc length by Gauss-Legendre quadrature)
and interpolated again on the parameter ``s = k h``: the result is a C2 curve whose parameter is
arc length (the deviation is measured by :func:`arc_length_error`) and whose segment index is
``floor(s / h)``, so evaluation needs no search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicHermiteSpline, CubicSpline

_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W = 0.5 * _GL_W


@dataclass(frozen=True)
class UniformCubic:
    """Planar C2 cubic spline ``r(s)`` with knots at ``s = k h``, ``k = 0..n``.

    ``coef`` has shape ``(4, n, 2)``: on segment ``k``, with ``u = s - k h`` in ``[0, h]``,
    ``r = ((c0 u + c1) u + c2) u + c3``. Closed curves are periodic with period ``n h``.
    Evaluation gathers one segment row per point from tables built at construction
    (``(n, 4, 2)``: the coefficients, and ``3 c0, 2 c1, c2, 6 c0`` for the derivatives; the
    same rows as lists of floats for :meth:`point`, one point without numpy's per-call cost).
    """

    coef: NDArray[np.float64]
    h: float
    closed: bool

    def __post_init__(self) -> None:
        c0, c1, c2 = self.coef[0], self.coef[1], self.coef[2]
        seg = np.ascontiguousarray(np.moveaxis(self.coef, 0, 1))
        dseg = np.ascontiguousarray(np.stack([3.0 * c0, 2.0 * c1, c2, 6.0 * c0], axis=1))
        for arr in (seg, dseg):
            arr.setflags(write=False)
        object.__setattr__(self, "_seg", seg)
        object.__setattr__(self, "_dseg", dseg)
        object.__setattr__(self, "_rows", seg.reshape(-1, 8).tolist())
        object.__setattr__(self, "_drows", dseg.reshape(-1, 8).tolist())

    @property
    def derivative_table(self) -> NDArray[np.float64]:
        """(n, 4, 2): per segment ``3 c0, 2 c1, c2, 6 c0`` (read-only)."""
        return self._dseg

    @property
    def n(self) -> int:
        """Number of segments."""
        return self.coef.shape[1]

    @property
    def length(self) -> float:
        """Parameter range ``n h`` (m)."""
        return self.n * self.h

    def _locate(self, s: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """Segment index ``k`` and local parameter ``u = s - k h`` (m) of every ``s``."""
        s = np.asarray(s, dtype=float)
        if self.closed:
            s = np.mod(s, self.length)
        k = np.minimum(np.maximum(np.floor(s / self.h).astype(np.intp), 0), self.n - 1)
        return k, s - k * self.h

    def eval(self, s: ArrayLike, order: int = 0) -> tuple[NDArray[np.float64], ...]:
        """Return ``(r, r', ..., r^(order))`` at ``s``, each of shape ``s.shape + (2,)``.

        Open curves extrapolate with their end polynomials outside ``[0, length]``.
        """
        k, u = self._locate(s)
        u = u[..., None]
        c = self._seg.take(k, axis=0)
        out = [((c[..., 0, :] * u + c[..., 1, :]) * u + c[..., 2, :]) * u + c[..., 3, :]]
        if order >= 1:
            d = self._dseg.take(k, axis=0)
            out.append((d[..., 0, :] * u + d[..., 1, :]) * u + d[..., 2, :])
            if order >= 2:
                out.append(d[..., 3, :] * u + d[..., 1, :])
        return tuple(out)

    def point(self, s: float) -> tuple[float, float, float, float, float, float]:
        """``(x, y, x', y', x'', y'')`` at one ``s`` (m) in plain floats: :meth:`eval` of
        order 2 with the same arithmetic (a closed curve's ``s`` taken modulo its length)."""
        s = float(s)
        if self.closed:
            s = s % (self.n * self.h)
        q = s / self.h
        k = min(max(math.floor(q), 0), self.n - 1) if math.isfinite(q) else 0
        u = s - k * self.h
        c = self._rows[k]      # c0x c0y c1x c1y c2x c2y c3x c3y
        d = self._drows[k]     # 3c0, 2c1, c2, 6c0 (x, y)
        return (((c[0] * u + c[2]) * u + c[4]) * u + c[6],
                ((c[1] * u + c[3]) * u + c[5]) * u + c[7],
                (d[0] * u + d[2]) * u + d[4], (d[1] * u + d[3]) * u + d[5],
                d[6] * u + d[2], d[7] * u + d[3])

    def curvature_at(self, s: float) -> float:
        """:meth:`curvature` at one ``s`` (m) as a float (1/m; same arithmetic)."""
        _, _, x1, y1, x2, y2 = self.point(s)
        return (x1 * y2 - y1 * x2) / math.sqrt(x1 * x1 + y1 * y1) ** 3

    def tangent(self, s: ArrayLike) -> NDArray[np.float64]:
        """``r'(s)``, shape ``s.shape + (2,)`` (unit length up to the arc-length error)."""
        k, u = self._locate(s)
        u = u[..., None]
        d = self._dseg.take(k, axis=0)
        return (d[..., 0, :] * u + d[..., 1, :]) * u + d[..., 2, :]

    def curvature(self, s: ArrayLike) -> NDArray[np.float64]:
        """Signed curvature ``(r' x r'') / |r'|^3`` (1/m, > 0 turning left), shape ``s.shape``."""
        k, u = self._locate(s)
        d = self._dseg.take(k, axis=0)
        a, b, c, e = d[..., 0, :], d[..., 1, :], d[..., 2, :], d[..., 3, :]
        u2 = u[..., None]
        d1 = (a * u2 + b) * u2 + c
        d2 = e * u2 + b
        x1, y1 = d1[..., 0], d1[..., 1]
        return (x1 * d2[..., 1] - y1 * d2[..., 0]) / np.sqrt(x1 * x1 + y1 * y1) ** 3


def _chord_spline(xy: NDArray[np.float64], closed: bool) -> CubicSpline:
    pts = np.vstack([xy, xy[:1]]) if closed else xy
    t = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    return CubicSpline(t, pts, bc_type="periodic" if closed else "not-a-knot")


def _cumulative_arc(spl: CubicSpline, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Arc length from ``t[0]`` to every ``t`` (5-point Gauss-Legendre per interval)."""
    dt = np.diff(t)
    nodes = t[:-1, None] + dt[:, None] * _GL_X[None, :]
    speed = np.linalg.norm(spl(nodes, 1), axis=-1)
    return np.concatenate([[0.0], np.cumsum(dt * (speed @ _GL_W))])


def _dense_grid(knots: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    """Refine a knot vector so that no interval exceeds ``step``; keeps every knot."""
    m = np.maximum(1, np.ceil(np.diff(knots) / step).astype(np.intp))
    seg = np.repeat(np.arange(len(m)), m)
    frac = (np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m)) / np.repeat(m, m)
    return np.append(knots[seg] + frac * np.diff(knots)[seg], knots[-1])


def fit_arc_length_spline(xy: NDArray[np.float64], closed: bool, h_target: float = 1.0,
                          min_segments: int = 64
                          ) -> tuple[UniformCubic, NDArray[np.float64]]:
    """Interpolate points ``xy`` (n, 2) by an arc-length parameterised spline.

    ``h_target`` is the wanted knot spacing (m); at least ``min_segments`` segments are used.
    Returns the spline and the arc-length position ``s`` (m) of every input point on it.
    Closed: ``xy`` must not repeat its first point at the end.
    """
    spl0 = _chord_spline(xy, closed)
    grid = _dense_grid(spl0.x, 0.25 * h_target)
    arc = _cumulative_arc(spl0, grid)
    speed = np.linalg.norm(spl0(grid, 1), axis=-1)
    t_of_s = CubicHermiteSpline(arc, grid, 1.0 / speed)
    total = float(arc[-1])
    n = max(min_segments, int(np.ceil(total / h_target)))
    h = total / n
    s_k = h * np.arange(n + 1)
    pts = spl0(t_of_s(s_k))
    if closed:
        pts[-1] = pts[0]
    new = CubicSpline(s_k, pts, bc_type="periodic" if closed else "not-a-knot")
    s_pts = arc[np.searchsorted(grid, spl0.x[: len(xy)])]
    return UniformCubic(np.ascontiguousarray(new.c), h, closed), s_pts


def arc_length_error(curve: UniformCubic) -> float:
    """Max over knots of |true arc length from 0 - parameter s| / total length."""
    k = np.arange(curve.n)
    nodes = (k[:, None] + _GL_X[None, :]) * curve.h
    speed = np.linalg.norm(curve.eval(nodes, 1)[1], axis=-1)
    arc = np.concatenate([[0.0], np.cumsum(curve.h * (speed @ _GL_W))])
    return float(np.max(np.abs(arc - curve.h * np.arange(curve.n + 1))) / curve.length)
