"""Convex obstacle-free regions in the Frenet (s, e1) plane: A [s, e1]ᵀ ≤ b for the MPC.

Coordinates: s arc length (m, unwrapped near the ego: obstacles of a closed track are shifted by
multiples of L to lie next to it), e1 lateral offset (m, + left). The region is a polygon for
the position of the ego's reference point, so obstacles (opponent footprint boxes) are inflated
by the ego's half size plus a tube margin, ``inflate = (d_s, d_e)``, and the lane bounds are
pulled in by ``d_e``. Free space is limited to the window [s0 - back, s0 + ahead] around the
ego's position s0 and to the (pulled-in) lane; lane bounds that vary along s enter as convex
obstacles (one quadrilateral per sampled segment outside the lane).

Backends
- ``"iris"``: pydrake's IRIS (Deits & Tedrake 2014), the field's reference implementation,
  started from a small ellipse elongated along s (``iris_start_axes``): from pydrake's default
  circle it more often converges to a region across the lane instead of along it.
- ``"halfplane"``: built-in, no pydrake: the domain box, then obstacles in order of distance
  from the seed; each one not yet excluded gets one half-plane keeping the seed inside — the
  line through its point closest to the seed, normal to the seed-to-point direction (the
  reference code's rule, IRIS's first step with a circle), or the line of one of its own
  edges when that leaves a larger polygon (lane segments; boxes beside the seed, whose closest
  point is a corner). With ``contain_se`` (the ego, when the seed is a point of the plan ahead
  of it) a half-plane that keeps that point inside too wins over a larger one that does not
  (candidates also include the line through the obstacle's point closest to the segment
  from the seed to that point). If pydrake is not importable, ``"iris"`` falls back to it with
  one warning.
Redundant rows are removed and rows are normalised (‖A_i‖ = 1, so b - A z is a distance, m).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.errors import ConfigError, SolverError
from dartmpc.planning.prediction import Prediction, signed_gap, wrap_s

FloatArray = NDArray[np.float64]
BACKENDS = ("iris", "halfplane")
_TOL = 1e-9
_warned_no_pydrake = False


class _Road(Protocol):
    def width_left(self, s: ArrayLike) -> FloatArray: ...
    def width_right(self, s: ArrayLike) -> FloatArray: ...


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in (s, e1): s in [s_min, s_max], e1 in [e_min, e_max] (m)."""

    s_min: float
    s_max: float
    e_min: float
    e_max: float

    @classmethod
    def around(cls, s: float, e: float, length: float, width: float) -> Box:
        """The footprint box of a vehicle centred at (s, e) (m)."""
        return cls(s - 0.5 * length, s + 0.5 * length, e - 0.5 * width, e + 0.5 * width)

    def inflated(self, d_s: float, d_e: float) -> Box:
        """Grown by d_s along s and d_e along e1 on each side (m)."""
        return Box(self.s_min - d_s, self.s_max + d_s, self.e_min - d_e, self.e_max + d_e)

    def shifted(self, ds: float) -> Box:
        """Moved by ds along s (m)."""
        return Box(self.s_min + ds, self.s_max + ds, self.e_min, self.e_max)

    def vertices(self) -> FloatArray:
        """(4, 2) corners [s, e1], counter-clockwise."""
        return np.array(
            [[self.s_min, self.e_min], [self.s_max, self.e_min],
             [self.s_max, self.e_max], [self.s_min, self.e_max]]
        )

    def contains(self, se: ArrayLike, tol: float = 1e-6) -> bool:
        """Whether point [s, e1] lies in the box's interior shrunk by ``tol``."""
        s, e = np.asarray(se, float)
        return bool(
            self.s_min + tol < s < self.s_max - tol and self.e_min + tol < e < self.e_max - tol
        )


@dataclass(frozen=True)
class LaneBounds:
    """Lane bounds sampled along s: e1 of the left bound (> right) and of the right bound (m)."""

    s: FloatArray  # (n,) ascending, unwrapped arc length (m)
    left: FloatArray  # (n,) e1 of the left boundary (m, typically > 0)
    right: FloatArray  # (n,) e1 of the right boundary (m, typically < 0)

    def __post_init__(self) -> None:
        s, lft, rgt = (np.asarray(a, float) for a in (self.s, self.left, self.right))
        if s.ndim != 1 or s.size < 2 or lft.shape != s.shape or rgt.shape != s.shape:
            raise ConfigError("lane bounds need >= 2 samples of s, left and right of one length")
        if np.any(np.diff(s) <= 0) or not np.all(np.isfinite(np.r_[s, lft, rgt])):
            raise ConfigError("lane bounds need finite values and strictly ascending s")
        if np.any(lft <= rgt):
            raise ConfigError("lane bounds: left bound must lie left of the right bound")
        for name, arr in (("s", s), ("left", lft), ("right", rgt)):
            object.__setattr__(self, name, arr)

    @classmethod
    def uniform(cls, s_lo: float, s_hi: float, left: float, right: float) -> LaneBounds:
        """A straight lane e1 in [right, left] for s in [s_lo, s_hi] (m)."""
        return cls(np.array([s_lo, s_hi]), np.array([left, left]), np.array([right, right]))

    @classmethod
    def from_road(
        cls,
        road: _Road,
        s0: float,
        back: float,
        ahead: float,
        *,
        ds: float = 2.0,
        track_length: float | None = None,
    ) -> LaneBounds:
        """Sample a road's widths (a Track works) every ``ds`` m over [s0 - back, s0 + ahead]."""
        n = max(int(np.ceil((back + ahead) / ds)) + 1, 2)
        s = np.linspace(s0 - back, s0 + ahead, n)
        sw = wrap_s(s, track_length)
        return cls(s, np.asarray(road.width_left(sw), float), -np.asarray(road.width_right(sw)))

    def at(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(left, right) bounds interpolated at s (held constant beyond the samples)."""
        return np.interp(s, self.s, self.left), np.interp(s, self.s, self.right)


@dataclass(frozen=True)
class ConvexRegion:
    """Polygon {z = [s, e1] : A z ≤ b}; unpacks as ``A, b = region``."""

    A: FloatArray  # (m, 2), unit rows
    b: FloatArray  # (m,) m
    seed: FloatArray  # (2,) the free point the region was grown from
    backend: str  # backend actually used

    def __iter__(self):
        return iter((self.A, self.b))

    def contains(self, se: ArrayLike, tol: float = 1e-9) -> NDArray[np.bool_]:
        """Whether point(s) [..., 2] satisfy every row (within ``tol``, m)."""
        z = np.asarray(se, float)
        return np.all(z @ self.A.T <= self.b + tol, axis=-1)

    def vertices(self) -> FloatArray:
        """(n, 2) polygon corners, counter-clockwise."""
        return polygon_vertices(self.A, self.b, self.seed)

    @property
    def area(self) -> float:
        """Area of the polygon (m²)."""
        return polygon_area(self.vertices())


def clip_polygon(poly: FloatArray, a: FloatArray, b: float) -> FloatArray:
    """Sutherland–Hodgman: the part of convex polygon ``poly`` (n, 2) with a·z ≤ b."""
    if len(poly) == 0:
        return poly
    val = poly @ a - b
    out = []
    n = len(poly)
    for i in range(n):
        p, q, vp, vq = poly[i], poly[(i + 1) % n], val[i], val[(i + 1) % n]
        if vp <= 0:
            out.append(p)
        if (vp < 0 < vq) or (vq < 0 < vp):
            out.append(p + (q - p) * (vp / (vp - vq)))
    return np.array(out).reshape(-1, 2)


def polygon_area(poly: FloatArray) -> float:
    """Area (m²) of a simple polygon given by its vertices in order (shoelace formula)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_vertices(
    A: FloatArray, b: FloatArray, center: ArrayLike, size: float = 1e6
) -> FloatArray:
    """Vertices of {A z ≤ b} (intersected with a square of half side ``size`` around center)."""
    c = np.asarray(center, float)
    poly = c + size * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    for a_i, b_i in zip(A, b):
        poly = clip_polygon(poly, a_i, b_i)
    return poly


def _unit_row(a: FloatArray, b: float) -> tuple[FloatArray, float]:
    n = float(np.linalg.norm(a))
    return a / n, float(b) / n


def _closest_point(poly: FloatArray, z: FloatArray) -> FloatArray:
    """Point of convex polygon ``poly`` (its boundary; z is outside) closest to z."""
    p, q = poly, np.roll(poly, -1, axis=0)
    e = q - p
    t = np.clip(np.einsum("ij,ij->i", z - p, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300),
                0.0, 1.0)
    cand = p + t[:, None] * e
    return cand[np.argmin(np.sum((cand - z) ** 2, axis=1))]


def _inside_polygon(poly: FloatArray, z: FloatArray, tol: float = 1e-6) -> bool:
    """Whether z is in the interior of counter-clockwise convex polygon ``poly``."""
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * (z[1] - poly[:, 1]) - e[:, 1] * (z[0] - poly[:, 0])
    length = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-300)
    return bool(np.all(cross / length > tol))


def _closest_to_segment(poly: FloatArray, p: FloatArray, q: FloatArray
                        ) -> tuple[FloatArray, FloatArray]:
    """(point of convex polygon ``poly``, point of the segment [p, q]) at the smallest distance
    (the segment assumed outside the polygon: the caller checks the separation)."""
    best = [(_closest_point(poly, z), z) for z in (p, q)]
    d = q - p
    dd = float(d @ d)
    if dd > _TOL:
        t = np.clip((poly - p) @ d / dd, 0.0, 1.0)
        best += [(v, p + t_i * d) for v, t_i in zip(poly, t)]
    return min(best, key=lambda pair: float(np.sum((pair[0] - pair[1]) ** 2)))


def _halfplane_rows(
    seed: FloatArray, polys: Sequence[FloatArray], lo: FloatArray, hi: FloatArray,
    contain: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Greedy separating half-planes over the domain box [lo, hi], nearest obstacle first.

    An obstacle that still meets the current polygon gets one half-plane that keeps the seed
    strictly inside: the line through its point closest to the seed (normal along the
    seed-to-point direction), or one of its own edges' lines, whichever leaves the larger
    polygon (an edge wins e.g. for lane segments and for a box beside the seed, where the
    closest point is a corner and its line would cut the free space diagonally).

    ``contain``: a further point (the ego behind a seed ahead on its plan) that the half-plane
    keeps strictly inside too whenever one of the candidates does — then also the line through
    the obstacle's point closest to the segment seed–``contain``, normal to the gap (both
    points inside). The largest polygon alone picks e.g. the strip beside an obstacle ahead
    over the stretch before it as soon as the strip is longer, while the ego is still in the
    obstacle's lane: a region that excludes the ego's own position (``docs/tuning.md``,
    "Obstacle layer")."""
    A = [np.array([1.0, 0.0]), np.array([-1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, -1.0])]
    b = [hi[0], -lo[0], hi[1], -lo[1]]
    region = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    if not polys:
        return np.array(A), np.array(b)
    closest = [_closest_point(P, seed) for P in polys]
    order = np.argsort([np.sum((c - seed) ** 2) for c in closest], kind="stable")
    for i in order:
        P = polys[i]
        rest = P
        for a_i, b_i in zip(A, b):
            rest = clip_polygon(rest, a_i, b_i)
        if polygon_area(rest) <= _TOL:
            continue  # already excluded
        n = closest[i] - seed
        cands = [_unit_row(n, float(n @ closest[i]))]
        for v, e in zip(P, np.roll(P, -1, axis=0) - P):
            if e @ e > _TOL:  # counter-clockwise: the obstacle lies left of each edge
                a_e = np.array([-e[1], e[0]])
                cands.append(_unit_row(a_e, float(a_e @ v)))
        if contain is not None:
            c_p, c_z = _closest_to_segment(P, seed, contain)
            n_c = c_p - c_z
            if n_c @ n_c > _TOL:
                a_c, b_c = _unit_row(n_c, float(n_c @ c_p))
                if np.all(P @ a_c >= b_c - 1e-9):  # a separating line (segment outside P)
                    cands.append((a_c, b_c))
        best, best_area, best_keeps = None, -1.0, False
        for a_c, b_c in cands:
            if a_c @ seed >= b_c - 1e-6:
                continue  # would not keep the seed strictly inside
            keeps = contain is not None and bool(a_c @ contain < b_c - 1e-6)
            if best_keeps and not keeps:
                continue
            area = polygon_area(clip_polygon(region, a_c, b_c))
            if (keeps and not best_keeps) or area > best_area + 1e-9:
                best, best_area, best_keeps = (a_c, b_c), area, keeps
        a_c, b_c = best if best is not None else cands[0]
        A.append(a_c)
        b.append(b_c)
        region = clip_polygon(region, a_c, b_c)
    return np.array(A), np.array(b)


def preload_iris() -> None:
    """Import pydrake's IRIS now (seconds on first use; no-op when unavailable): for callers
    whose first region's wall-clock time is a computation delay."""
    _import_iris()


def _import_iris():
    """pydrake's IRIS pieces, or None (with one warning per process) when unavailable."""
    global _warned_no_pydrake
    try:
        from pydrake.geometry.optimization import (
            HPolyhedron,
            Hyperellipsoid,
            Iris,
            IrisOptions,
            VPolytope,
        )
    except ImportError:
        if not _warned_no_pydrake:
            warnings.warn(
                "pydrake is not importable: convex_region uses the built-in 'halfplane' backend",
                RuntimeWarning,
                stacklevel=3,
            )
            _warned_no_pydrake = True
        return None
    return HPolyhedron, Hyperellipsoid, Iris, IrisOptions, VPolytope


def _iris_rows(
    seed: FloatArray,
    polys: Sequence[FloatArray],
    lo: FloatArray,
    hi: FloatArray,
    iris,
    iteration_limit: int,
    start_axes: tuple[float, float] | None,
) -> tuple[FloatArray, FloatArray]:
    HPolyhedron, Hyperellipsoid, Iris, IrisOptions, VPolytope = iris
    opts = IrisOptions()
    opts.require_sample_point_is_contained = True
    opts.iteration_limit = iteration_limit
    if start_axes is not None:  # shrunk to stay clear of every obstacle and the domain edge
        clear = min([np.linalg.norm(_closest_point(P, seed) - seed) for P in polys]
                    + [*(seed - lo), *(hi - seed)])
        axes = np.asarray(start_axes, float)
        axes = axes * min(1.0, 0.5 * clear / axes.max())
        opts.starting_ellipse = Hyperellipsoid.MakeAxisAligned(axes, seed)
    domain = HPolyhedron.MakeBox(lo, hi)
    obstacles = [VPolytope(np.ascontiguousarray(P.T)) for P in polys]
    try:
        region = Iris(obstacles, seed, domain, opts)
    except RuntimeError as exc:  # e.g. the seed ends up outside every candidate region
        raise SolverError(f"IRIS failed: {exc}") from exc
    return np.asarray(region.A(), float), np.asarray(region.b(), float)


def _normalise_prune(
    A: FloatArray, b: FloatArray, center: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Unit rows, duplicates and redundant rows removed (a row stays if it carries an edge)."""
    norm = np.linalg.norm(A, axis=1)
    keep = norm > 1e-12
    A, b = A[keep] / norm[keep, None], b[keep] / norm[keep]
    verts = polygon_vertices(A, b, center)
    if len(verts) < 3:
        raise SolverError("convex region is empty")
    on = np.abs(verts @ A.T - b) <= 1e-7 * np.maximum(1.0, np.abs(b))  # (n_vert, m)
    rows, seen = [], []
    for i in range(A.shape[0]):
        pts = verts[on[:, i]]
        if len(pts) < 2 or np.ptp(pts, axis=0).max() <= 1e-9:
            continue
        if any(np.allclose(A[i], A[j], atol=1e-9) and abs(b[i] - b[j]) <= 1e-9 for j in seen):
            continue
        seen.append(i)
        rows.append(i)
    return A[rows], b[rows]


def opponent_boxes(
    prediction: Prediction, steps: Sequence[int] | slice | None = None
) -> list[Box]:
    """Footprint boxes of the predicted opponents; with several steps, the bounding box of each
    opponent's footprints over them (s unwrapped from the first step on closed tracks)."""
    idx = np.arange(prediction.s.shape[1])[steps if steps is not None else slice(0, 1)]
    out = []
    for i in range(prediction.n):
        s = prediction.s[i, idx[0]] + signed_gap(
            prediction.s[i, idx], prediction.s[i, idx[0]], prediction.track_length
        )
        e = prediction.e[i, idx]
        hl, hw = 0.5 * prediction.length[i], 0.5 * prediction.width[i]
        out.append(Box(s.min() - hl, s.max() + hl, e.min() - hw, e.max() + hw))
    return out


def convex_region(
    seed_se: ArrayLike,
    obstacles: Sequence[Box],
    lane_bounds: LaneBounds,
    *,
    backend: str = "iris",
    inflate: tuple[float, float] = (0.0, 0.0),
    window: tuple[float, float] = (10.0, 40.0),
    path_se: ArrayLike | None = None,
    contain_se: ArrayLike | None = None,
    track_length: float | None = None,
    iteration_limit: int = 20,
    iris_start_axes: tuple[float, float] | None = (0.5, 0.05),
) -> ConvexRegion:
    """Convex obstacle-free polygon {A [s, e1]ᵀ ≤ b} around the ego position ``seed_se``.

    ``obstacles``: footprint boxes (m); ``inflate = (d_s, d_e)``: ego half length/width plus
    tube margin (m), added to every obstacle and taken off the lane; ``window = (back, ahead)``
    (m) around the ego's s; ``path_se`` (K, 2): the planned path, whose first free point within
    the window seeds the region when the ego's own position is not free; ``contain_se`` (2,):
    a point the region should contain too when it can — the ego's own position when
    ``seed_se`` is a point of its plan ahead (``halfplane`` only, see the module docstring;
    ``iris`` grows its region from the seed alone); ``track_length`` (m) for closed tracks;
    ``iris_start_axes`` (m): semi-axes (s, e1) of IRIS's initial ellipse at the seed —
    elongated along s it favours regions along the direction of travel (None: pydrake's
    default tiny circle). Raises SolverError when no free seed exists."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown convex-region backend {backend!r} (use iris or halfplane)")
    ego = np.asarray(seed_se, float).reshape(2)
    d_s, d_e = (float(x) for x in inflate)
    back, ahead = (float(x) for x in window)
    if not np.all(np.isfinite(ego)) or min(d_s, d_e, back, ahead) < 0 or back + ahead <= 0:
        raise ConfigError("convex_region needs a finite seed, inflate >= 0 and a positive window")
    s_lo, s_hi = ego[0] - back, ego[0] + ahead
    keep = None
    if contain_se is not None:
        keep = np.asarray(contain_se, float).reshape(2).copy()
        if not np.all(np.isfinite(keep)):
            raise ConfigError("convex_region: contain_se must be a finite point [s, e1]")
        keep[0] = ego[0] + signed_gap(keep[0], ego[0], track_length)

    # lane (pulled in by d_e) sampled over the window
    inner = lane_bounds.s[(lane_bounds.s > s_lo) & (lane_bounds.s < s_hi)]
    s_l = np.concatenate([[s_lo], inner, [s_hi]])
    left, right = lane_bounds.at(s_l)
    left, right = left - d_e, right + d_e
    e_lo, e_hi = float(right.min()), float(left.max())
    if e_hi - e_lo <= _TOL:
        raise SolverError("lane is narrower than the inflated ego: no free space")
    lo, hi = np.array([s_lo, e_lo]), np.array([s_hi, e_hi])
    polys: list[FloatArray] = []  # convex obstacles, counter-clockwise
    for k in range(len(s_l) - 1):
        sa, sb = s_l[k], s_l[k + 1]
        if min(left[k], left[k + 1]) < e_hi - _TOL:  # e1 <= left(s) is binding somewhere
            top = e_hi + 1.0
            polys.append(np.array([[sa, left[k]], [sb, left[k + 1]], [sb, top], [sa, top]]))
        if max(right[k], right[k + 1]) > e_lo + _TOL:  # e1 >= right(s) is binding somewhere
            bot = e_lo - 1.0
            polys.append(np.array([[sa, bot], [sb, bot], [sb, right[k + 1]], [sa, right[k]]]))
    n_lane = len(polys)
    for box in obstacles:
        centre = 0.5 * (box.s_min + box.s_max)
        near = ego[0] + signed_gap(centre, ego[0], track_length)
        g = box.shifted(near - centre).inflated(d_s, d_e)
        if g.s_max > s_lo and g.s_min < s_hi and g.e_max > e_lo and g.e_min < e_hi:
            polys.append(g.vertices())

    # seed: the ego, else the first free point of the planned path inside the window
    cands = [ego]
    if path_se is not None:
        path = np.asarray(path_se, float).reshape(-1, 2).copy()
        path[:, 0] = ego[0] + signed_gap(path[:, 0], ego[0], track_length)
        cands += list(path)

    def free(z: FloatArray) -> bool:
        if not (s_lo + _TOL < z[0] < s_hi - _TOL):
            return False
        l_z, r_z = (float(v) for v in lane_bounds.at(z[0]))
        if not (r_z + d_e + 1e-6 < z[1] < l_z - d_e - 1e-6):
            return False
        return not any(_inside_polygon(P, z, tol=-1e-6) for P in polys[n_lane:])

    seed = next((z for z in cands if free(z)), None)
    if seed is None:
        raise SolverError("no collision-free seed for the convex region (ego and path blocked)")

    used = backend
    iris = _import_iris() if backend == "iris" else None
    if iris is None:
        used = "halfplane"
        A, b = _halfplane_rows(seed, polys, lo, hi, keep)
    else:
        A, b = _iris_rows(seed, polys, lo, hi, iris, iteration_limit, iris_start_axes)
    A, b = _normalise_prune(A, b, seed)
    return ConvexRegion(A=A, b=b, seed=seed.copy(), backend=used)
