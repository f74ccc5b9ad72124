"""Robust tube of Plan A: ancillary LQR gain K, disturbance-invariant set Z, tightening.

Per operating point (speed bin centre ``v``, curvature class ``κ``; state ``x_op = [0, 0, 0, 0,
v, 0, 0]``, steady pedal ``u_op = [0, K_f v / K_p]``) the controller model
(:mod:`dartmpc.control.model.dynamics`) is discretised with the MPC step ``dt`` (ZOH) to ``(A, B)``:

- ``K`` from the discrete LQR (:func:`dartmpc.control.model.lqr.dlqr`) with diagonal ``Q``, ``R``
  (:class:`TubeConfig`); the low-level law is ``u = ū + K (x − x̄)``, ``A_K = A + B K``.
- ``W`` an axis-aligned box (half widths per state component, per MPC step) bounding the
  one-step residual between plant and model, see :func:`identify_disturbance`.
- ``Z``: outer approximation of the minimal robust positively invariant set (Raković, Kerrigan,
  Kouramas, Mayne 2005): the smallest ``s`` with ``A_K^s W ⊆ α W`` for ``α ≤ alpha_target``,
  ``α = max_i (|A_K^s| w)_i / w_i`` (exact for a box), then
  ``Z = (1 − α)^{-1} ⊕_{i<s} A_K^i W`` — robustly positively invariant and containing the mRPI
  set. Its ``7 s`` generators are kept (``G_full``) for the delay-aware initial set; the
  tightening uses ``G``, Girard's box reduction of it to at most ``max_generators`` columns
  (an outer approximation, so tightening with it is conservative).

Scheduling over speed: the sets in use must cover the operating envelope, so that a switch to
a neighbouring bin never leaves the tube (``Z_k`` covered by the set used in bin ``k+1`` and
``k−1``). Each bin therefore tightens with the convex hull of its own and its neighbours' Z
(speed and curvature neighbours): ``h(a) = max_j h_{Z_j}(a)``, exact support function of
``conv(∪_j Z_j)``, the smallest convex outer bound of the union (``Tube.G_cover``). Input
tightening uses the bin's own K on that hull (the low-level loop applies the plan's K).

Invariance is exact for ``G_full`` (Raković's set, verified in the tests by support functions);
the reduced ``G`` contains it, so tightening with ``G`` is valid (conservative) but ``G`` itself
need not be invariant — use ``G_full`` where invariance is needed (:meth:`Tube.initial_set`).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, discretize
from dartmpc.control.model.lqr import dlqr
from dartmpc.control.tube.zonotope import reduce_generators, support
from dartmpc.errors import ConfigError, SolverError

GeneratorSets = ArrayLike | tuple[ArrayLike, ...] | list[ArrayLike]


def support_hull(G: GeneratorSets, dirs: ArrayLike) -> NDArray:
    """Support function of ``conv(∪_j G_j [-1,1]^m)``: ``max_j Σ |aᵀ G_j|``; a single
    generator matrix is the plain zonotope support function."""
    if isinstance(G, (tuple, list)):
        if len(G) == 0:
            return np.max([], axis=0)   # numpy's own refusal of an empty hull
        # the elementwise maximum over the sets (np.max over the stacked supports, without
        # the stack; supports are >= +0, NaN propagates either way)
        h = support(G[0], dirs)
        for g in G[1:]:
            h = np.maximum(h, support(g, dirs))
        return h
    return support(G, dirs)


def tighten_state(A_rows: ArrayLike, b: ArrayLike, G: GeneratorSets) -> NDArray:
    """Right-hand sides of ``A_rows x̄ ≤ b`` tightened by Z (generators ``G``, or the hull of
    several): ``b − h_Z(A_rows)``."""
    return np.asarray(b, dtype=float) - support_hull(G, A_rows)


def tighten_input(C_rows: ArrayLike, d: ArrayLike, K: ArrayLike, G: GeneratorSets) -> NDArray:
    """Right-hand sides of ``C_rows ū ≤ d`` tightened by K Z: ``d − h_Z(Kᵀ C_rows)``."""
    C = np.asarray(C_rows, dtype=float)
    return np.asarray(d, dtype=float) - support_hull(G, C @ np.asarray(K, dtype=float))


@dataclass(frozen=True)
class TubeConfig:
    """Design choices of the tube (frozen; hashable, used as the cache key).

    q_diag: LQR state weights for [e1 (m), ė1 (m/s), e2 (rad), ė2 (rad/s), v_x (m/s), s (m),
    δ_a (rad)] (Bryson: 1 / acceptable deviation²); r_diag: input weights for [δ (rad), p];
    alpha_target: required ``α`` of the mRPI approximation; max_steps: cap on ``s``;
    max_generators: columns of the reduced Z; speed_edges: bin edges (m/s), operating point at
    each bin centre, speeds outside use the end bins; kappa_edges: edges of |κ| (1/m) of the
    curvature classes (empty: one class at κ = 0).
    """

    q_diag: tuple[float, ...] = (1 / 0.2**2, 1 / 1.0**2, 1 / 0.05**2, 1 / 0.5**2, 1 / 1.0**2,
                                 1 / 0.5**2, 1 / 0.05**2)
    r_diag: tuple[float, ...] = (1 / 0.05**2, 1 / 0.5**2)
    alpha_target: float = 0.05
    max_steps: int = 400
    max_generators: int = 42
    speed_edges: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 65.0, 80.0)
    kappa_edges: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.q_diag) != MODEL.nx or len(self.r_diag) != MODEL.nu:
            raise ConfigError(f"TubeConfig needs {MODEL.nx} state and {MODEL.nu} input weights")
        if min(self.r_diag) <= 0 or min(self.q_diag) < 0:
            raise ConfigError("LQR weights must be positive (R) / non-negative (Q)")
        if not 0 < self.alpha_target < 1:
            raise ConfigError(f"alpha_target must be in (0, 1), got {self.alpha_target}")
        e = np.asarray(self.speed_edges)
        if e.size < 2 or np.any(np.diff(e) <= 0) or e[0] <= 0:
            raise ConfigError("speed_edges must be >= 2 increasing positive speeds")
        k = np.asarray(self.kappa_edges)
        if k.size and (np.any(np.diff(k) <= 0) or k[0] <= 0):
            raise ConfigError("kappa_edges must be increasing positive curvatures")
        if self.max_generators < MODEL.nx:
            raise ConfigError(f"max_generators must be >= {MODEL.nx}")

    @property
    def speed_centres(self) -> NDArray:
        e = np.asarray(self.speed_edges)
        return 0.5 * (e[:-1] + e[1:])

    @property
    def kappa_centres(self) -> NDArray:
        """|κ| of each curvature class: 0 and the midpoints of consecutive edges, then the last
        edge (classes ``[0, k1), [k1, k2), ..., [k_n, ∞)``)."""
        k = np.concatenate([[0.0], np.asarray(self.kappa_edges, dtype=float)])
        if k.size == 1:
            return k
        return np.concatenate([0.5 * (k[:-1] + k[1:]), k[-1:]])


@dataclass(frozen=True)
class Tube:
    """Tube of one operating point. ``G`` (7, m) generators of Z (zero-centred, outer); ``K``
    (2, 7); ``W`` (7,) half widths; ``A`` (7, 7), ``B`` (7, 2) the bin's discrete model at speed
    ``vx`` (m/s) and curvature ``kappa`` (1/m); ``s``, ``alpha`` of the mRPI approximation;
    ``G_full`` the unreduced (invariant) generators; ``G_cover`` the reduced generators of this
    bin and its neighbours, whose convex hull is the set used for tightening."""

    K: NDArray
    G: NDArray
    W: NDArray
    s: int
    alpha: float
    A: NDArray
    B: NDArray
    vx: float
    kappa: float
    G_full: NDArray = field(repr=False)
    G_cover: tuple[NDArray, ...] = field(default=(), repr=False)

    @property
    def A_K(self) -> NDArray:
        return self.A + self.B @ self.K

    @property
    def cover(self) -> tuple[NDArray, ...]:
        return self.G_cover or (self.G,)

    def support(self, dirs: ArrayLike) -> NDArray:
        """Support function of the set used for tightening (hull of ``G_cover``), dirs (..., 7)."""
        return support_hull(self.cover, dirs)

    def tighten_state(self, A_rows: ArrayLike, b: ArrayLike) -> NDArray:
        """``b − h(A_rows)``: constraints ``A_rows x̄ ≤ b`` on the nominal state."""
        return tighten_state(A_rows, b, self.cover)

    def tighten_input(self, C_rows: ArrayLike, d: ArrayLike) -> NDArray:
        """``d − h(Kᵀ C_rows)``: constraints ``C_rows ū ≤ d`` on the nominal input."""
        return tighten_input(C_rows, d, self.K, self.cover)

    def accumulated_disturbance(self, n: int) -> NDArray:
        """Generators (7, 7 n) of ``⊕_{j<n} A_K^j W``: the spread, after ``n`` MPC steps of
        tube feedback, of the true state around a disturbance-free prediction (the delay shift
        of the paper's eq. "objective function robust", ``n = ceil(t_d / dt)``)."""
        return _disturbance_sum(self.A_K, self.W, int(n))

    def initial_set(self, n: int, max_generators: int | None = None) -> NDArray:
        """Generators of a zonotope inside ``Z ⊖ ⊕_{j<n} A_K^j W`` (the paper's delay-aware
        initial-condition set for ``x_{t_d|t} − x̄_0``).

        Since Z is robustly invariant, ``Z ⊇ A_K^n Z ⊕ ⊕_{j<n} A_K^j W``, hence
        ``A_K^n Z ⊆ Z ⊖ ⊕_{j<n} A_K^j W``. ``A_K^n`` is applied to the unreduced generators;
        keeping only the ``max_generators`` longest columns (default: as many as ``G``) gives a
        subset, so the result stays an inner approximation. ``x̄_0 = x_{t_d|t}`` is always
        admissible.
        """
        M = np.linalg.matrix_power(self.A_K, int(n)) @ self.G_full
        keep = self.G.shape[1] if max_generators is None else int(max_generators)
        order = np.argsort(-np.linalg.norm(M, axis=0))
        return M[:, order[:keep]]


def _disturbance_sum(A_K: NDArray, W: NDArray, n: int) -> NDArray:
    cols, P = [], np.diag(W)
    for _ in range(n):
        cols.append(P)
        P = A_K @ P
    return np.hstack(cols) if cols else np.zeros((MODEL.nx, 0))


def mrpi_outer(A_K: NDArray, W: NDArray, alpha_target: float,
               max_steps: int) -> tuple[NDArray, int, float]:
    """Raković et al. (2005) outer approximation of the mRPI set of ``x⁺ = A_K x + w``, w ∈ box W.

    Returns ``(G_full, s, α)`` with ``G_full = (1 − α)^{-1} [W, A_K W, ..., A_K^{s−1} W]``
    (generators, box W as ``diag(W)``) and ``A_K^s W ⊆ α W``, ``α ≤ alpha_target``.
    """
    W = np.asarray(W, dtype=float)
    if np.any(W <= 0):
        raise ConfigError("disturbance box W needs positive half widths in every component")
    M = np.eye(MODEL.nx)
    for s in range(1, max_steps + 1):
        M = A_K @ M
        alpha = float(np.max((np.abs(M) @ W) / W))
        if alpha <= alpha_target:
            return _disturbance_sum(A_K, W, s) / (1.0 - alpha), s, alpha
    raise SolverError(f"mRPI approximation: A_K^s W ⊆ {alpha_target} W not reached within "
                      f"{max_steps} steps (spectral radius "
                      f"{max(abs(np.linalg.eigvals(A_K))):.4f})")


def operating_point(vx: float, p: ControllerParams) -> tuple[NDArray, NDArray]:
    """Straight-line steady state at speed ``vx``: ``x_op`` (7,), ``u_op`` (2,)."""
    x = np.zeros(MODEL.nx)
    x[MODEL.index.VX] = vx
    u = np.zeros(MODEL.nu)
    u[MODEL.input.PEDAL] = p.K_f * vx / p.K_p
    return x, u


def build_tube(p: ControllerParams, dt: float, W: ArrayLike, vx: float, kappa: float = 0.0,
               config: TubeConfig = TubeConfig()) -> Tube:
    """(K, Z) of one operating point (speed ``vx`` m/s, curvature ``kappa`` 1/m, step ``dt`` s)."""
    x, u = operating_point(vx, p)
    A, B, _ = discretize(x, u, kappa, p, dt)
    K = dlqr(A, B, np.diag(config.q_diag), np.diag(config.r_diag))[0]
    Wv = np.asarray(W, dtype=float).reshape(MODEL.nx)
    G_full, s, alpha = mrpi_outer(A + B @ K, Wv, config.alpha_target, config.max_steps)
    return Tube(K=K, G=reduce_generators(G_full, config.max_generators), W=Wv, s=s,
                alpha=alpha, A=A, B=B, vx=float(vx), kappa=float(kappa), G_full=G_full)


@dataclass(frozen=True)
class TubeSchedule:
    """Tubes over speed bins × curvature classes (see the module docstring for the covering
    rule). ``tubes[i][j]``: speed bin i, curvature class j."""

    config: TubeConfig
    dt: float
    tubes: tuple[tuple[Tube, ...], ...]

    @classmethod
    def build(cls, params: ControllerParams, dt: float, W: ArrayLike,
              config: TubeConfig = TubeConfig()) -> TubeSchedule:
        """Build (cached on the arguments) for MPC step ``dt`` (s) and disturbance ``W``:
        (7,) one box for all bins, or (n_speed_bins, 7) one box per speed bin."""
        Wa = np.asarray(W, dtype=float)
        nb = len(config.speed_edges) - 1
        if Wa.shape == (MODEL.nx,):
            Wa = np.tile(Wa, (nb, 1))
        if Wa.shape != (nb, MODEL.nx):
            raise ConfigError(f"W must have shape (7,) or ({nb}, 7), got {Wa.shape}")
        if not np.all(np.isfinite(Wa)):
            raise ConfigError("W must be finite")
        return _build_cached(params, float(dt), tuple(map(tuple, Wa.tolist())), config)

    def at(self, vx: float, kappa: float = 0.0) -> Tube:
        """Tube of the speed bin containing ``vx`` (m/s) and the curvature class of ``|κ|``.

        Speeds outside the edges use the end bins (NaN: the last, as ``np.searchsorted``).
        Plain-Python bisection on the config's edge tuples: called once per MPC cycle.
        """
        cfg = self.config
        i = min(max(bisect_right(cfg.speed_edges, vx) - 1, 0), len(self.tubes) - 1)
        return self.tubes[i][bisect_right(cfg.kappa_edges, abs(kappa))]


@lru_cache(maxsize=16)
def _build_cached(params: ControllerParams, dt: float, W: tuple[tuple[float, ...], ...],
                  config: TubeConfig) -> TubeSchedule:
    if not dt > 0:
        raise ConfigError(f"dt must be > 0, got {dt}")
    rows: list[list[Tube]] = []
    for v, w in zip(config.speed_centres, W):
        rows.append([build_tube(params, dt, w, float(v), float(k), config)
                     for k in config.kappa_centres])
    ni, nj = len(rows), len(rows[0])
    for i in range(ni):
        for j in range(nj):
            nb = [(a, b) for a, b in ((i, j), (i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                  if 0 <= a < ni and 0 <= b < nj]
            rows[i][j] = replace(rows[i][j], G_cover=tuple(rows[a][b].G for a, b in nb))
    return TubeSchedule(config=config, dt=dt, tubes=tuple(tuple(r) for r in rows))
