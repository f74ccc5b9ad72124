"""Load-time validation of centre-line data and the boundary self-intersection check.

Hard errors (:class:`~dartmpc.errors.TrackError`, one line naming the problem and the row):
fewer than 4 points, non-finite numbers, non-positive widths, a point equal to its predecessor
or to any other point, coordinates, lengths and widths out of range, a closed track whose
points are collinear, a centre line shorter than 4 times its widest cross-section.
A closed track whose last point equals its first is accepted (the repeat is dropped).

Self-intersecting boundaries are a *warning* (:class:`TrackWarning`), not an error: real
circuits (TUM database) have corners whose inner width exceeds the centre-line radius, where the
offset boundary folds over itself, and figure-eight layouts whose boundaries cross at a bridge.
Such tracks are still drivable along the centre line and the Frenet transform stays valid within
``|e| < 1/|kappa|``; refusing them would refuse real data. The warning names where (s, m).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from dartmpc.errors import TrackError


class TrackWarning(UserWarning):
    """A track is usable but suspicious (e.g. its boundaries self-intersect)."""


def validate_centerline(xy: NDArray[np.float64], w_right: NDArray[np.float64],
                        w_left: NDArray[np.float64], *, closed: bool,
                        rows: Sequence[str] | None = None, where: str = ""
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Check centre-line points (n, 2) and widths (n,), m; return them cleaned.

    ``rows[i]`` names point ``i`` in messages (default ``"point i"``); ``where`` prefixes them
    (e.g. the file path). Raises :class:`TrackError` on the first problem found.
    """
    pre = f"{where}: " if where else ""
    try:
        xy = np.asarray(xy, dtype=float)
        w_right, w_left = np.asarray(w_right, dtype=float), np.asarray(w_left, dtype=float)
    except (TypeError, ValueError):
        raise TrackError(f"{pre}centre line and widths must be numbers") from None
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise TrackError(f"{pre}centre line must have shape (n, 2), got {xy.shape}")
    try:
        w_right = np.broadcast_to(w_right, xy.shape[:1]).copy()
        w_left = np.broadcast_to(w_left, xy.shape[:1]).copy()
    except ValueError:
        raise TrackError(f"{pre}widths must be scalars or have one value per point "
                         f"({len(xy)})") from None
    names = list(rows) if rows is not None else [f"point {i}" for i in range(len(xy))]
    for label, arr in (("coordinate", xy), ("right width", w_right), ("left width", w_left)):
        bad = ~np.isfinite(arr.reshape(len(xy), -1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackError(f"{pre}non-finite {label} at {names[i]}")
    for label, arr in (("right", w_right), ("left", w_left)):
        if (arr <= 0).any():
            i = int(np.argmax(arr <= 0))
            raise TrackError(f"{pre}non-positive {label} width {arr[i]:g} m at {names[i]}")
    if closed and len(xy) > 1 and np.array_equal(xy[0], xy[-1]):
        xy, w_right, w_left, names = xy[:-1], w_right[:-1], w_left[:-1], names[:-1]
    if len(xy) < 4:
        raise TrackError(f"{pre}a track needs at least 4 distinct points, got {len(xy)}")
    same = np.all(np.diff(xy, axis=0) == 0.0, axis=1)
    if same.any():
        i = int(np.argmax(same)) + 1
        raise TrackError(f"{pre}repeated point at {names[i]} (equal to {names[i - 1]})")
    _check_scale(xy, w_right, w_left, closed, names, pre)
    return xy, w_right, w_left


MAX_COORDINATE_M = 1e6
"""Largest |x|, |y| of a centre-line point (m)."""
MAX_LENGTH_M = 1e6
"""Longest centre line (m)."""
MAX_WIDTH_M = 200.0
"""Largest distance from the centre line to a boundary (m)."""
MIN_LENGTH_M = 20.0
"""Shortest centre line (m); it must also be at least 4 times the widest cross-section."""


def _check_scale(xy: NDArray[np.float64], w_right: NDArray[np.float64],
                 w_left: NDArray[np.float64], closed: bool, names: list[str], pre: str) -> None:
    """Degenerate geometry: sizes out of range, collinear points, a point visited twice."""
    big = np.abs(xy).max(axis=1) > MAX_COORDINATE_M
    if big.any():
        i = int(np.argmax(big))
        raise TrackError(f"{pre}coordinate beyond {MAX_COORDINATE_M:g} m at {names[i]}")
    for label, arr in (("right", w_right), ("left", w_left)):
        if (arr > MAX_WIDTH_M).any():
            i = int(np.argmax(arr > MAX_WIDTH_M))
            raise TrackError(f"{pre}{label} width {arr[i]:g} m at {names[i]} is more than "
                             f"{MAX_WIDTH_M:g} m")
    pts = np.vstack([xy, xy[:1]]) if closed else xy
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    widest = float((w_right + w_left).max())
    if length > MAX_LENGTH_M:
        raise TrackError(f"{pre}centre line of {length:.3g} m is longer than {MAX_LENGTH_M:g} m")
    if length < max(MIN_LENGTH_M, 4.0 * widest):
        raise TrackError(f"{pre}centre line of {length:.3g} m is too short for its width "
                         f"({widest:.3g} m; need >= {max(MIN_LENGTH_M, 4.0 * widest):.3g} m)")
    centred = xy - xy.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if closed and sv[-1] <= 1e-9 * sv[0]:
        raise TrackError(f"{pre}all points are collinear: a closed track needs a loop")
    tol = 1e-6 * max(length, 1.0)
    pairs = cKDTree(xy).query_pairs(r=tol, output_type="ndarray")
    if len(pairs):
        gap = np.abs(pairs[:, 0] - pairs[:, 1])
        if closed:
            gap = np.minimum(gap, len(xy) - gap)
        far = pairs[gap > 1]
        if len(far):
            i, j = sorted(map(int, far[0]))
            raise TrackError(f"{pre}point {names[j]} repeats {names[i]} (the centre line "
                             "passes the same point twice)")


def _segments_cross(p1, p2, q1, q2) -> NDArray[np.bool_]:
    """Proper intersection of segments p1p2 and q1q2 (arrays (m, 2))."""
    def orient(a, b, c):
        return np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                       - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return ((orient(p1, p2, q1) * orient(p1, p2, q2) < 0)
            & (orient(q1, q2, p1) * orient(q1, q2, p2) < 0))


def boundary_crossings(s: NDArray[np.float64], left: NDArray[np.float64],
                       right: NDArray[np.float64], closed: bool) -> list[tuple[float, float]]:
    """Pairs ``(s_a, s_b)`` (m) where boundary polylines (sampled at ``s``) cross.

    Both boundaries are checked against themselves and each other; neighbouring segments of the
    same polyline are not compared.
    """
    polys = [np.vstack([left, left[:1]]) if closed else left,
             np.vstack([right, right[:1]]) if closed else right]
    a = np.concatenate([p[:-1] for p in polys])
    b = np.concatenate([p[1:] for p in polys])
    nseg = len(polys[0]) - 1
    seg_s = np.concatenate([s[:nseg], s[:nseg]])
    side = np.repeat([0, 1], nseg)
    idx = np.concatenate([np.arange(nseg), np.arange(nseg)])
    half = np.linalg.norm(b - a, axis=1).max()
    pairs = cKDTree(0.5 * (a + b)).query_pairs(r=half * 1.01 + 1e-9, output_type="ndarray")
    if len(pairs) == 0:
        return []
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.abs(idx[i] - idx[j])
    if closed:
        gap = np.minimum(gap, nseg - gap)
    keep = (side[i] != side[j]) | (gap > 1)
    i, j = i[keep], j[keep]
    hit = _segments_cross(a[i], b[i], a[j], b[j])
    return [(float(seg_s[p]), float(seg_s[q])) for p, q in zip(i[hit], j[hit])]
