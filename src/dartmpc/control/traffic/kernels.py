"""Compiled collision rows of Plan B's guard QP (optional extra ``fast``: numba).

:func:`guard_collision_rows` is, for the opponents in range of the nominal, what
``SafetyGuard._collision_rows`` computes with numpy: the constant-velocity prediction
(:func:`dartmpc.planning.prediction.predict_constant_velocity`) on the guard's time grid,
the opponents within ``max_gap`` of the nominal at some step (``cbf._prepare``), the
linearised collision h (:func:`dartmpc.control.traffic.cbf.linearise_collision_h`) unrolled
onto single steps (:func:`~dartmpc.control.traffic.cbf.collision_step_rows`) and the rows
padded to the QP's fixed count (:func:`~dartmpc.control.traffic.cbf.pack_step_rows`, A = 0,
b = +inf) — one loop instead of ~80 numpy calls on (n_opp, N+1) arrays (a third of the
guard's QP data per cycle with an opponent). The same operations on the same numbers in the
same order as the numpy path, so the same bits (tested). More opponents in range than rows
(``pack_step_rows``' selection by margin) is left to the numpy path: the kernel returns the
count in range and writes nothing then. Validation (non-finite observations, the time grid,
the ellipse's semi-axes) stays with the caller, which takes the numpy path (and its typed
errors) on anything it would reject.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_S, _E1 = 5, 0   # controller state roles (dartmpc.control.model.declaration: e1 0, s 5)


@njit(cache=True, inline="always")
def _signed_gap(a: float, b: float, length: float) -> float:
    d = a - b
    if length < 0.0:
        return d
    return np.mod(d + 0.5 * length, length) - 0.5 * length


@njit(cache=True, error_model="numpy")   # x / 0 -> inf / nan, as in numpy
def guard_collision_rows(s_nom: np.ndarray, e1_nom: np.ndarray, opp: np.ndarray,
                         d_s: np.ndarray, d_e: np.ndarray, t: np.ndarray, decay: np.ndarray,
                         length: float, max_gap: float, A: np.ndarray, b: np.ndarray) -> int:
    """Opponents in range (count); when it is at most ``A.shape[1]`` their rows are written
    into ``A`` (N, M, 7; zeroed here) and ``b`` (N, M; +inf where unused).

    ``s_nom``, ``e1_nom`` (N+1,): the nominal's s and e1 (m); ``opp`` (n, 4): each
    opponent's observed ``s, e, vs, ve`` (m, m/s); ``d_s``, ``d_e`` (n,): its ellipse's
    semi-axes (m); ``t`` (N+1,): the prediction's times after the observation (s);
    ``decay`` (N,): ``(1 − γ)^k``, k = 1..N; ``length`` (m): a closed track's length, < 0
    on an open road (no wrap); ``max_gap`` (m)."""
    n1 = s_nom.shape[0]
    n = opp.shape[0]
    M = A.shape[1]
    ps = np.empty((n, n1))
    pe = np.empty((n, n1))
    near = np.empty(n, dtype=np.int64)
    n_near = 0
    for o in range(n):
        gmin = np.inf
        for k in range(n1):
            x = opp[o, 0] + opp[o, 2] * t[k]
            if length >= 0.0:
                x = np.mod(x, length)
            ps[o, k] = x
            pe[o, k] = opp[o, 1] + opp[o, 3] * t[k]
            g = abs(_signed_gap(s_nom[k], x, length))
            if g < gmin:
                gmin = g
        if gmin <= max_gap:
            near[n_near] = o
            n_near += 1
    if n_near > M:
        return n_near
    _write_rows(s_nom, e1_nom, ps, pe, d_s, d_e, decay, length, near, n_near, A, b)
    return n_near


@njit(cache=True, inline="always", error_model="numpy")
def _write_rows(s_nom: np.ndarray, e1_nom: np.ndarray, ps: np.ndarray, pe: np.ndarray,
                d_s: np.ndarray, d_e: np.ndarray, decay: np.ndarray, length: float,
                near: np.ndarray, n_near: int, A: np.ndarray, b: np.ndarray) -> None:
    """The rows of the opponents ``near[:n_near]`` (predicted centres ``ps``, ``pe`` (n, N+1))
    into ``A`` / ``b`` (zeroed / +inf first): ``linearise_collision_h`` at the nominal's steps
    unrolled onto single steps (``collision_step_rows``), the numpy path's operations in its
    order."""
    n1 = s_nom.shape[0]
    N = n1 - 1
    A[:] = 0.0
    b[:] = np.inf
    gs = np.empty(n1)
    ge = np.empty(n1)
    c = np.empty(n1)
    for j in range(n_near):
        o = near[j]
        ds, de = d_s[o], d_e[o]
        for k in range(n1):
            s = s_nom[k]
            s_o = s - _signed_gap(s, ps[o, k], length)
            u0 = (s - s_o) / ds
            u1 = (e1_nom[k] - pe[o, k]) / de
            r = np.sqrt(u0 * u0 + u1 * u1)
            if r < 1e-9:
                u0, u1, r = 0.0, 1.0, 1.0
            if r < 1.0:
                u0, u1 = u0 / r, u1 / r
            s_l = s_o + u0 * ds
            e_l = pe[o, k] + u1 * de
            gs[k] = 2.0 * u0 / ds
            ge[k] = 2.0 * u1 / de
            h_l = u0 * u0 + u1 * u1 - 1.0
            c[k] = h_l - gs[k] * s_l - ge[k] * e_l
        h0 = gs[0] * s_nom[0] + ge[0] * e1_nom[0] + c[0]
        for k in range(N):
            A[k, j, _S] = -gs[k + 1]
            A[k, j, _E1] = -ge[k + 1]
            b[k, j] = c[k + 1] - decay[k] * h0


@njit(cache=True, error_model="numpy")   # x / 0 -> inf / nan, as in numpy
def layer_collision_rows(s_nom: np.ndarray, e1_nom: np.ndarray, ps: np.ndarray,
                         pe: np.ndarray, d_s: np.ndarray, d_e: np.ndarray,
                         decay: np.ndarray, length: float, A: np.ndarray,
                         b: np.ndarray) -> int:
    """Plan A's obstacle-layer collision rows (``ObstacleLayer._collision_rows`` before the
    tube's tightening): the opponents' predicted centres ``ps``, ``pe`` (n, N+1; m) on the
    nominal's steps, every opponent whose smallest |s gap| to the nominal ``s_nom`` over the
    horizon is at most the largest one + 1 m (the layer's ``max_gap``: all of them), their
    rows into the first columns of ``A`` (N, M, 7) and ``b`` (N, M) in opponent order (the
    rest A = 0, b = +inf). Returns the count in range, nothing written when it exceeds M,
    and -1 (nothing written) when a gap is NaN (the numpy path decides then). ``decay``
    (N,): ``(1 − γ)^k``, k = 1..N; ``length``: a closed track's length (m), < 0 open."""
    n1 = s_nom.shape[0]
    n = ps.shape[0]
    M = A.shape[1]
    gmin = np.empty(n)
    gmax = -np.inf
    for o in range(n):
        lo = np.inf
        for k in range(n1):
            g = abs(_signed_gap(s_nom[k], ps[o, k], length))
            if math.isnan(g):
                return -1
            lo = min(lo, g)
            gmax = max(gmax, g)
        gmin[o] = lo
    far = gmax + 1.0
    near = np.empty(n, dtype=np.int64)
    n_near = 0
    for o in range(n):
        if gmin[o] <= far:
            near[n_near] = o
            n_near += 1
    if n_near > M:
        return n_near
    _write_rows(s_nom, e1_nom, ps, pe, d_s, d_e, decay, length, near, n_near, A, b)
    return n_near
