"""Zonotopes ``{c + G ξ : ‖ξ‖∞ ≤ 1}`` with support-function arithmetic in numpy.

Generic polytope libraries do not scale to the 7-D tubes of the controller; everything the tube
MPC needs is a support function ``h(a) = aᵀc + Σ_j |aᵀ g_j|``, linear maps and Minkowski sums
(generator concatenation), plus an outer generator-count reduction (Girard 2005, box method).
Units are those of the space the zonotope lives in (here the controller state, see
:mod:`dartmpc.control.model.dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from dartmpc.errors import ConfigError


def support(G: ArrayLike, dirs: ArrayLike) -> NDArray:
    """Support function of the zero-centred zonotope ``G [-1, 1]^m`` in directions ``dirs``.

    ``G`` (n, m), ``dirs`` (..., n); returns (...) with ``h(a) = Σ_j |aᵀ g_j|``.
    """
    return np.abs(np.asarray(dirs, dtype=float) @ np.asarray(G, dtype=float)).sum(axis=-1)


def reduce_generators(G: ArrayLike, max_generators: int) -> NDArray:
    """Girard's box reduction: an outer approximation with at most ``max_generators`` columns.

    The generators with the smallest ``‖g‖₁ − ‖g‖∞`` are replaced by their interval hull
    (n axis-aligned generators); the others are kept. Zero columns are dropped first.
    """
    G = np.asarray(G, dtype=float)
    n = G.shape[0]
    if max_generators < n:
        raise ConfigError(f"max_generators must be >= the dimension {n}, got {max_generators}")
    G = G[:, np.abs(G).sum(axis=0) > 0.0]
    if G.shape[1] <= max_generators:
        return G
    score = np.abs(G).sum(axis=0) - np.abs(G).max(axis=0)
    order = np.argsort(score)
    n_box = G.shape[1] - (max_generators - n)
    boxed, kept = G[:, order[:n_box]], G[:, order[n_box:]]
    return np.hstack([kept, np.diag(np.abs(boxed).sum(axis=1))])


@dataclass(frozen=True)
class Zonotope:
    """Zonotope with centre ``c`` (n,) and generator matrix ``G`` (n, m)."""

    c: NDArray
    G: NDArray

    def __post_init__(self) -> None:
        c = np.asarray(self.c, dtype=float).reshape(-1)
        G = np.asarray(self.G, dtype=float).reshape(c.size, -1)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "G", G)

    @classmethod
    def box(cls, half_widths: ArrayLike, c: ArrayLike | None = None) -> Zonotope:
        """Axis-aligned box ``|x − c| ≤ half_widths`` (diagonal generators)."""
        hw = np.asarray(half_widths, dtype=float).reshape(-1)
        if np.any(hw < 0):
            raise ConfigError("box half widths must be >= 0")
        return cls(np.zeros(hw.size) if c is None else np.asarray(c, dtype=float), np.diag(hw))

    @property
    def dim(self) -> int:
        return self.c.size

    @property
    def n_generators(self) -> int:
        return self.G.shape[1]

    def support(self, dirs: ArrayLike) -> NDArray:
        """``h(a) = aᵀc + Σ_j |aᵀ g_j|`` for ``dirs`` (..., n)."""
        d = np.asarray(dirs, dtype=float)
        return d @ self.c + support(self.G, d)

    def linear_map(self, M: ArrayLike) -> Zonotope:
        M = np.asarray(M, dtype=float)
        return Zonotope(M @ self.c, M @ self.G)

    def minkowski_sum(self, other: Zonotope) -> Zonotope:
        return Zonotope(self.c + other.c, np.hstack([self.G, other.G]))

    def scale(self, a: float) -> Zonotope:
        """``a Z`` about the origin."""
        return Zonotope(a * self.c, a * self.G)

    def reduce(self, max_generators: int) -> Zonotope:
        """Outer approximation with at most ``max_generators`` generators (Girard)."""
        return Zonotope(self.c, reduce_generators(self.G, max_generators))

    def interval_hull(self) -> NDArray:
        """Half widths of the smallest axis-aligned box about ``c`` containing the zonotope."""
        return np.abs(self.G).sum(axis=1)

    def contains(self, points: ArrayLike, tol: float = 1e-9) -> NDArray:
        """Exact membership of ``points`` (k, n): LP ``min ‖ξ‖∞ s.t. G ξ = x − c``; bool (k,).

        A point is inside when the optimum is ≤ 1 + tol. Points outside the interval hull are
        rejected without an LP.
        """
        P = np.atleast_2d(np.asarray(points, dtype=float)) - self.c
        hull = self.interval_hull()
        out = np.zeros(P.shape[0], dtype=bool)
        n, m = self.G.shape
        # variables [ξ (m), t]: min t s.t. G ξ = y, −t ≤ ξ_j ≤ t
        cost = np.zeros(m + 1)
        cost[-1] = 1.0
        eye = np.eye(m)
        A_ub = np.vstack([np.hstack([eye, -np.ones((m, 1))]), np.hstack([-eye, -np.ones((m, 1))])])
        b_ub = np.zeros(2 * m)
        A_eq = np.hstack([self.G, np.zeros((n, 1))])
        bounds = [(None, None)] * m + [(0, None)]
        for i, y in enumerate(P):
            if np.any(np.abs(y) > hull * (1 + tol) + tol):
                continue
            res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=y, bounds=bounds,
                          method="highs")
            out[i] = res.status == 0 and res.fun <= 1.0 + tol
        return out
