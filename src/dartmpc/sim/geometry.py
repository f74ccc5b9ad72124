"""Oriented boxes (vehicle footprints): corners, overlap and exact distance, in plain floats.

A box is given by its centre (x, y) in the world frame (m), heading psi (rad, from +x,
counter-clockwise), length along the heading and width across it (m). Corners are returned
counter-clockwise as a tuple of four (x, y) tuples, starting front-left.
"""

from __future__ import annotations

import math

import numpy as np

Corners = tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]


def box_corners(x: float, y: float, psi: float, length: float, width: float) -> Corners:
    """The four corners of an oriented box (front-left, rear-left, rear-right, front-right)."""
    c, s = math.cos(psi), math.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    ax, ay = hl * c, hl * s  # half length along the heading
    bx, by = -hw * s, hw * c  # half width to the left
    return (
        (x + ax + bx, y + ay + by),
        (x - ax + bx, y - ay + by),
        (x - ax - bx, y - ay - by),
        (x + ax - bx, y + ay - by),
    )


def box_corners_array(
    x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Vectorised :func:`box_corners`: (n, 4, 2) corners for n poses."""
    c, s = np.cos(psi), np.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    ax, ay, bx, by = hl * c, hl * s, -hw * s, hw * c
    out = np.empty((len(x), 4, 2))
    for j, (sa, sb) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        out[:, j, 0] = x + sa * ax + sb * bx
        out[:, j, 1] = y + sa * ay + sb * by
    return out


def _separated_on_axes(a: Corners, b: Corners) -> bool:
    """True when one of ``a``'s two edge normals separates the boxes (strictly)."""
    for i in (0, 1):
        (x0, y0), (x1, y1) = a[i], a[i + 1]
        nx, ny = y1 - y0, x0 - x1
        pa = [nx * px + ny * py for px, py in a]
        pb = [nx * px + ny * py for px, py in b]
        if max(pa) < min(pb) or max(pb) < min(pa):
            return True
    return False


def boxes_overlap(a: Corners, b: Corners) -> bool:
    """Separating-axis test of two oriented boxes; touching counts as overlap."""
    return not (_separated_on_axes(a, b) or _separated_on_axes(b, a))


def _point_segment_sq(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / den if den > 0.0 else 0.0
    t = 0.0 if t < 0.0 else (min(t, 1.0))
    qx, qy = ax + t * dx - px, ay + t * dy - py
    return qx * qx + qy * qy


def box_distance(a: Corners, b: Corners) -> float:
    """Exact Euclidean distance between two oriented boxes (m); 0 when they overlap.

    For disjoint convex polygons the minimum is attained between a vertex of one and an edge
    of the other, so the minimum over those 32 vertex-edge pairs is exact.
    """
    if boxes_overlap(a, b):
        return 0.0
    best = math.inf
    for p, q in ((a, b), (b, a)):
        for px, py in p:
            for i in range(4):
                (x0, y0), (x1, y1) = q[i], q[(i + 1) % 4]
                d = _point_segment_sq(px, py, x0, y0, x1, y1)
                best = min(best, d)
    return math.sqrt(best)
