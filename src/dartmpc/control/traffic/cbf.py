"""Collision and convex-region control barrier functions as affine rows for the MPC.

The MPC state is x = [e1, ė1, e2, ė2, v_x, s, δ_a] (m, m/s, rad, rad/s, m/s, m, rad); the rows
act on the stacked nominal states X = [x̄_0; x̄_1; …; x̄_N] (flattened, length 7 (N+1)) as
``rows @ X >= lb``. Only the s and e1 components carry coefficients.

Collision (paper appendix): h = ((s - s_opp)/d_s)² + ((e1 - e_opp)/d_e)² - 1 ≥ 0, with the
opponent's predicted (s_opp, e_opp) per step. The paper's continuous second-order condition
ḧ + 2λḣ + λ²h ≥ 0 becomes, in discrete time with (1 - γ) = exp(-λ Δt) (see
:func:`gamma_from_lambda`), the pair
    h_1 - (1 - γ) h_0 ≥ 0                                   (first order, k = 0)
    h_{k+2} - 2(1 - γ) h_{k+1} + (1 - γ)² h_k ≥ 0            (second order, k = 0..N-2)
which together give h_{k+1} ≥ (1 - γ) h_k, hence h_k ≥ 0 for all k when h_0 ≥ 0. Each h_k is
linearised around the previous nominal trajectory (or, if that point is inside the ellipse,
around its projection onto the ellipse along the ray from the opponent). h is convex, so the
linearisation under-estimates it everywhere: rows satisfied by the linearised h keep the true
h ≥ 0 as well.

Region (paper eq. "cbf_constraints_A"): each row of A [s, e1]ᵀ ≤ b gives
h_i = a_i s + b_i e1 + c_i = b_i - A_i z ≥ 0 and the discrete CBF h_i(z_{k+1}) ≥ (1 - γ) h_i(z_k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.control.model.declaration import MODEL
from dartmpc.errors import ConfigError
from dartmpc.planning.prediction import signed_gap

FloatArray = NDArray[np.float64]
I = MODEL.index   # the controller model's state roles


@dataclass(frozen=True)
class CbfRows:
    """Affine constraints ``rows @ X >= lb`` on the flattened nominal states X (7 (N+1),)."""

    rows: FloatArray  # (m, 7 (N+1))
    lb: FloatArray  # (m,)
    step: NDArray[np.int_]  # (m,) first step k each row involves
    source: NDArray[np.int_]  # (m,) opponent index (collision) or half-plane index (region)
    kind: str  # "collision" or "region"

    @property
    def n_steps(self) -> int:
        """N + 1, the number of states the rows act on."""
        return self.rows.shape[1] // MODEL.nx

    def residual(self, x: ArrayLike) -> FloatArray:
        """rows @ X - lb for a state trajectory x (N+1, 7); ≥ 0 where satisfied."""
        return self.rows @ np.asarray(x, float).ravel() - self.lb

    @staticmethod
    def concat(parts: list[CbfRows], n_steps: int) -> CbfRows:
        """Stack several row sets (all on ``n_steps`` states); kind "mixed" when they differ."""
        if not parts:
            return CbfRows(np.zeros((0, MODEL.nx * n_steps)), np.zeros(0), np.zeros(0, int),
                           np.zeros(0, int), "mixed")
        kinds = {p.kind for p in parts}
        return CbfRows(
            rows=np.vstack([p.rows for p in parts]),
            lb=np.concatenate([p.lb for p in parts]),
            step=np.concatenate([p.step for p in parts]).astype(int),
            source=np.concatenate([p.source for p in parts]).astype(int),
            kind=kinds.pop() if len(kinds) == 1 else "mixed",
        )


def gamma_from_lambda(lam: float, dt: float) -> float:
    """Discrete CBF rate γ = 1 - exp(-λ Δt) matching the continuous decay rate λ (1/s)."""
    if lam <= 0 or dt <= 0:
        raise ConfigError("CBF rate lambda and step dt must be positive")
    return float(1.0 - np.exp(-lam * dt))


def safe_distances(
    ego_length: float, ego_width: float, opp_length: float, opp_width: float,
    margin: float = 0.0, *, cover_boxes: bool = True,
) -> tuple[float, float]:
    """Semi-axes (d_s, d_e) (m) of the collision ellipse for two footprint boxes.

    The half extents of the Minkowski sum are (L_ego + L_opp)/2 + margin and (W_ego + W_opp)/2
    + margin; with ``cover_boxes`` they are scaled by √2 so the ellipse contains that box."""
    hs = 0.5 * (ego_length + opp_length) + margin
    he = 0.5 * (ego_width + opp_width) + margin
    k = np.sqrt(2.0) if cover_boxes else 1.0
    return float(k * hs), float(k * he)


def collision_h(
    s: ArrayLike, e1: ArrayLike, s_opp: ArrayLike, e_opp: ArrayLike,
    d_s: ArrayLike, d_e: ArrayLike, track_length: float | None = None,
) -> FloatArray:
    """h = ((s - s_opp)/d_s)² + ((e1 - e_opp)/d_e)² - 1 (dimensionless; ≥ 0 is safe)."""
    ds = signed_gap(s, s_opp, track_length) / np.asarray(d_s, float)
    de = (np.asarray(e1, float) - np.asarray(e_opp, float)) / np.asarray(d_e, float)
    return ds**2 + de**2 - 1.0


def linearise_collision_h(
    s: ArrayLike, e1: ArrayLike, s_opp: ArrayLike, e_opp: ArrayLike,
    d_s: ArrayLike, d_e: ArrayLike, track_length: float | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Affine under-estimator h(s, e1) ≥ g_s s + g_e e1 + c of the collision h at each point.

    Linearised at (s, e1) itself when it is outside the ellipse, else at its projection onto
    the ellipse along the ray from the opponent's centre (straight left when at the centre).
    s and s_opp may be wrapped; the returned affine form is valid for the unwrapped s given.
    The arguments broadcast against each other (e.g. the nominal's steps (1, N+1) against
    several opponents' predictions (n_opp, N+1) and semi-axes (n_opp, 1))."""
    s = np.asarray(s, float)
    e1 = np.asarray(e1, float)
    e_opp = np.asarray(e_opp, float)
    s_o = s - signed_gap(s, s_opp, track_length)  # opponent unwrapped next to s
    u = np.stack([(s - s_o) / d_s, (e1 - e_opp) / d_e])
    r = np.sqrt(u[0] ** 2 + u[1] ** 2)
    at_centre = r < 1e-9
    u = np.where(at_centre, np.array([0.0, 1.0]).reshape(2, *([1] * s.ndim)), u)
    r = np.where(at_centre, 1.0, r)
    u = np.where(r < 1.0, u / r, u)  # projection onto the ellipse when inside
    s_l, e_l = s_o + u[0] * d_s, e_opp + u[1] * d_e
    g_s, g_e = 2.0 * u[0] / d_s, 2.0 * u[1] / d_e
    h_l = u[0] ** 2 + u[1] ** 2 - 1.0
    return g_s, g_e, h_l - g_s * s_l - g_e * e_l


def _prepare(
    x_nom: ArrayLike, s_opp: ArrayLike, e_opp: ArrayLike, d_s: ArrayLike, d_e: ArrayLike,
    gamma: float, track_length: float | None, max_gap: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.int_]]:
    """Validated arrays and the indices of the opponents within ``max_gap`` (m) of the nominal
    at some step."""
    x_nom = np.asarray(x_nom, float)
    if x_nom.ndim != 2 or x_nom.shape[1] != MODEL.nx or x_nom.shape[0] < 2:
        raise ConfigError("x_nom must have shape (N+1, 7) with N >= 1")
    if not 0.0 < gamma <= 1.0:
        raise ConfigError("CBF gamma must lie in (0, 1]")
    s_opp = np.atleast_2d(np.asarray(s_opp, float))
    e_opp = np.atleast_2d(np.asarray(e_opp, float))
    if s_opp.shape != e_opp.shape or s_opp.shape[1] != x_nom.shape[0]:
        raise ConfigError("opponent predictions must have shape (n_opp, N+1) like x_nom")
    n_opp = s_opp.shape[0]
    d_s = np.broadcast_to(np.asarray(d_s, float), (n_opp,))
    d_e = np.broadcast_to(np.asarray(d_e, float), (n_opp,))
    if np.any(d_s <= 0) or np.any(d_e <= 0):
        raise ConfigError("collision ellipse semi-axes must be positive")
    gap = np.abs(signed_gap(x_nom[None, :, I.S], s_opp, track_length))
    near = np.flatnonzero(gap.min(axis=1) <= max_gap) if n_opp else np.zeros(0, int)
    return x_nom, s_opp, e_opp, d_s, d_e, near


def collision_cbf_rows(
    x_nom: ArrayLike,
    s_opp: ArrayLike,
    e_opp: ArrayLike,
    d_s: ArrayLike,
    d_e: ArrayLike,
    *,
    gamma: float = 0.3,
    track_length: float | None = None,
    max_gap: float = 60.0,
) -> CbfRows:
    """Linearised discrete second-order collision-CBF rows (see module docstring).

    ``x_nom`` (N+1, 7): previous nominal trajectory (shifted to this cycle); ``s_opp``,
    ``e_opp`` (n_opp, N+1): opponents' predicted centres on the same steps (m); ``d_s``, ``d_e``:
    ellipse semi-axes (m), scalars or per opponent; ``gamma`` in (0, 1]; opponents whose
    |s gap| to the nominal stays above ``max_gap`` (m) over the horizon are left out."""
    x_nom, s_opp, e_opp, d_s, d_e, near = _prepare(
        x_nom, s_opp, e_opp, d_s, d_e, gamma, track_length, max_gap
    )
    n1 = x_nom.shape[0]
    q = 1.0 - gamma
    # step combinations: first order (k: 0, 1) and second order (k, k+1, k+2)
    combos = [((0, 1), (-q, 1.0))]
    combos += [((k, k + 1, k + 2), (q * q, -2 * q, 1.0)) for k in range(n1 - 2)]
    parts = []
    for i in near:
        g_s, g_e, c = linearise_collision_h(
            x_nom[:, I.S], x_nom[:, I.E1], s_opp[i], e_opp[i], d_s[i], d_e[i], track_length
        )
        rows = np.zeros((len(combos), n1, MODEL.nx))
        lb = np.zeros(len(combos))
        for r, (ks, ws) in enumerate(combos):
            for k, w in zip(ks, ws):
                rows[r, k, I.S] += w * g_s[k]
                rows[r, k, I.E1] += w * g_e[k]
                lb[r] -= w * c[k]
        parts.append(CbfRows(
            rows=rows.reshape(len(combos), -1), lb=lb,
            step=np.array([ks[0] for ks, _ in combos]), source=np.full(len(combos), i),
            kind="collision",
        ))
    if not parts:
        return CbfRows(np.zeros((0, MODEL.nx * n1)), np.zeros(0), np.zeros(0, int),
                       np.zeros(0, int), "collision")
    return CbfRows.concat(parts, n1)


def region_cbf_rows(
    A: ArrayLike, b: ArrayLike, n_steps: int, *, gamma: float = 0.3
) -> CbfRows:
    """Discrete CBF rows h_i(z_{k+1}) ≥ (1 - γ) h_i(z_k), k = 0..N-1, for h_i = b_i - A_i z.

    ``A`` (L, 2) acts on z = [s, e1] (m), ``b`` (L,) m; ``n_steps`` = N + 1 states. Row order:
    half-plane-major (all steps of row 0, then row 1, ...)."""
    A = np.atleast_2d(np.asarray(A, float))
    b = np.asarray(b, float).ravel()
    if A.shape != (b.size, 2):
        raise ConfigError("region rows need A of shape (L, 2) and b of shape (L,)")
    if n_steps < 2:
        raise ConfigError("region CBF rows need at least 2 steps")
    if not 0.0 < gamma <= 1.0:
        raise ConfigError("CBF gamma must lie in (0, 1]")
    q = 1.0 - gamma
    L, N = b.size, n_steps - 1
    rows = np.zeros((L, N, n_steps, MODEL.nx))
    k = np.arange(N)
    # -A z_{k+1} + (1 - γ) A z_k ≥ -γ b
    rows[:, k, k + 1, I.S] = -A[:, [0]]
    rows[:, k, k + 1, I.E1] = -A[:, [1]]
    rows[:, k, k, I.S] = q * A[:, [0]]
    rows[:, k, k, I.E1] = q * A[:, [1]]
    return CbfRows(
        rows=rows.reshape(L * N, -1), lb=np.repeat(-gamma * b, N),
        step=np.tile(k, L), source=np.repeat(np.arange(L), N), kind="region",
    )


@dataclass(frozen=True)
class StepRows:
    """Single-step rows ``A[k-1, j] · x̄_k ≤ b[k-1, j]`` for k = 1..N (the layout of
    ``dartmpc.control.qp.tube_mpc.QPData.extra_A/extra_b``; unused rows: A = 0, b = +inf)."""

    A: FloatArray  # (N, m, 7)
    b: FloatArray  # (N, m)

    def margin(self, x: ArrayLike) -> FloatArray:
        """b - A x̄_k per step and row for a trajectory x (N+1, 7); ≥ 0 where satisfied."""
        x = np.asarray(x, float)
        return self.b - np.einsum("kmi,ki->km", self.A, x[1:])


def collision_step_rows(
    x_nom: ArrayLike,
    s_opp: ArrayLike,
    e_opp: ArrayLike,
    d_s: ArrayLike,
    d_e: ArrayLike,
    *,
    gamma: float = 0.3,
    track_length: float | None = None,
    max_gap: float = 60.0,
) -> StepRows:
    """The collision CBF unrolled onto single steps: h̃_k(z_k) ≥ (1 - γ)^k h̃_0(z̄_0), k = 1..N.

    h̃_k is the linearisation of h at step k (as in :func:`collision_cbf_rows`), z̄_0 the (s, e1)
    of ``x_nom[0]`` (the MPC fixes x̄_0 = x_init). This is the tightest bound per step that the
    discrete first/second-order chains imply, so it fits an MPC that only takes rows on one
    state at a time; with h_0 ≥ 0 it keeps h_k ≥ 0. One row per step and opponent in range."""
    x_nom, s_opp, e_opp, d_s, d_e, opps = _prepare(
        x_nom, s_opp, e_opp, d_s, d_e, gamma, track_length, max_gap
    )
    n1 = x_nom.shape[0]
    N = n1 - 1
    A = np.zeros((N, opps.size, MODEL.nx))
    decay = (1.0 - gamma) ** np.arange(1, n1)
    # every opponent in range at once, (n_opp, N+1): elementwise the same arithmetic as one
    # opponent at a time
    g_s, g_e, c = linearise_collision_h(
        x_nom[None, :, I.S], x_nom[None, :, I.E1], s_opp[opps], e_opp[opps],
        d_s[opps, None], d_e[opps, None], track_length)
    h0 = g_s[:, 0] * x_nom[0, I.S] + g_e[:, 0] * x_nom[0, I.E1] + c[:, 0]
    # g·z_k + c_k ≥ decay_k h0   <=>   -g·z_k ≤ c_k - decay_k h0
    A[:, :, I.S], A[:, :, I.E1] = -g_s[:, 1:].T, -g_e[:, 1:].T
    return StepRows(A, c[:, 1:].T - decay[:, None] * h0[None, :])


def region_step_rows(
    A_region: ArrayLike, b_region: ArrayLike, x_nom: ArrayLike, *, gamma: float = 0.3
) -> StepRows:
    """The region CBF unrolled onto single steps: h_i(z_k) ≥ (1 - γ)^k h_i(z̄_0), k = 1..N,
    i.e. A_i z_k ≤ b_i - (1 - γ)^k (b_i - A_i z̄_0), z̄_0 = (s, e1) of ``x_nom[0]``; ``x_nom``
    (N+1, 7) only supplies z̄_0 and N."""
    Ar = np.atleast_2d(np.asarray(A_region, float))
    br = np.asarray(b_region, float).ravel()
    x_nom = np.asarray(x_nom, float)
    if Ar.shape != (br.size, 2) or x_nom.ndim != 2 or x_nom.shape[1] != MODEL.nx:
        raise ConfigError("region rows need A (L, 2), b (L,) and x_nom (N+1, 7)")
    if not 0.0 < gamma <= 1.0:
        raise ConfigError("CBF gamma must lie in (0, 1]")
    N = x_nom.shape[0] - 1
    h0 = br - Ar @ x_nom[0, [I.S, I.E1]]
    decay = (1.0 - gamma) ** np.arange(1, N + 1)
    A = np.zeros((N, br.size, MODEL.nx))
    A[:, :, I.S], A[:, :, I.E1] = Ar[:, 0], Ar[:, 1]
    return StepRows(A, br[None, :] - decay[:, None] * h0[None, :])


def pack_step_rows(parts: list[StepRows], max_rows: int, x_nom: ArrayLike) -> StepRows:
    """Merge row sets into exactly ``max_rows`` rows per step (the MPC's fixed pattern).

    Per step, the rows with the smallest margin at the nominal trajectory ``x_nom`` (N+1, 7)
    are kept when there are more than ``max_rows``; missing rows are padded with A = 0, b = +inf."""
    x_nom = np.asarray(x_nom, float)
    N = x_nom.shape[0] - 1
    if parts:
        A = np.concatenate([p.A for p in parts], axis=1)
        b = np.concatenate([p.b for p in parts], axis=1)
    else:
        A, b = np.zeros((N, 0, MODEL.nx)), np.zeros((N, 0))
    if A.shape[0] != N:
        raise ConfigError("step rows and x_nom disagree on the horizon N")
    if A.shape[1] > max_rows:
        margin = b - np.einsum("kmi,ki->km", A, x_nom[1:])
        keep = np.sort(np.argsort(margin, axis=1, kind="stable")[:, :max_rows], axis=1)
        A = np.take_along_axis(A, keep[:, :, None], axis=1)
        b = np.take_along_axis(b, keep, axis=1)
    pad = max_rows - A.shape[1]
    A = np.concatenate([A, np.zeros((N, pad, MODEL.nx))], axis=1)
    b = np.concatenate([b, np.full((N, pad), np.inf)], axis=1)
    return StepRows(A, b)
