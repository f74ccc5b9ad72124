"""Compiled candidate evaluation of the Frenet planner (optional extra ``fast``: numba).

:func:`best_candidate` is the combined-candidate part of
:meth:`dartmpc.planning.frenet.FrenetPlanner.plan` — kinematic limits, lane bounds and the
footprint-overlap check against every predicted opponent, the obstacle cost and the argmin —
as one loop over the (lateral, longitudinal) pairs instead of arrays over every pair, step
and opponent (0.2-0.5 M elements with three opponents). A pair's kinematic and lane checks
run over all its steps without an early exit (a branch-free loop the compiler vectorises;
the collision check still stops at the first overlap); the gaps along s to each opponent,
which depend on the longitudinal candidate only, once per longitudinal candidate. Same arithmetic per element as the numpy path in ``frenet`` (used without
numba); the obstacle cost is summed in step order (numpy sums pairwise), so costs agree to
roundoff and the chosen candidate is the same (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dartmpc.track.kernels import cubic_derivatives


@njit(cache=True, error_model="numpy")   # x / 0 -> inf / nan, as in numpy
def best_candidate(d: np.ndarray, dd: np.ndarray, ddd: np.ndarray, s: np.ndarray,
                   sd: np.ndarray, sdd: np.ndarray, kap_r: np.ndarray, wl: np.ndarray,
                   wr: np.ndarray, lon_ok: np.ndarray, c_lat: np.ndarray, c_lon: np.ndarray,
                   pred_s: np.ndarray, pred_e: np.ndarray, pred_len: np.ndarray,
                   pred_wid: np.ndarray, lim: np.ndarray, track_length: float
                   ) -> tuple[int, int, int, int, float]:
    """``(n_feasible, n_free, i, j, cost)`` of the best collision-free feasible pair (lateral
    ``i``, longitudinal ``j``; -1, -1, inf without one). Lateral ``d, dd, ddd`` (n_lat, K),
    longitudinal ``s, sd, sdd`` and the road's ``kap_r, wl, wr`` at ``s`` (n_lon, K), the
    separable costs ``c_lat`` (n_lat,) and ``c_lon`` (n_lon,) already weighted; opponents
    ``pred_s, pred_e`` (n_opp, K) and boxes ``pred_len, pred_wid`` (n_opp,);
    ``lim = [v_min, kappa_max, a_lat_max, ego_length, ego_width, lane_margin, margin_s,
    margin_e, k_obs]``; ``track_length`` < 0 on an open road."""
    v_min, kappa_max, a_lat_max = lim[0], lim[1], lim[2]
    ego_l, ego_w, lane_m, m_s, m_e, k_obs = lim[3], lim[4], lim[5], lim[6], lim[7], lim[8]
    n_lat, K = d.shape
    n_lon = s.shape[0]
    n_opp = pred_s.shape[0]
    closed = track_length >= 0.0
    half_L = 0.5 * track_length
    n_feas = 0
    n_free = 0
    bi, bj, best = -1, -1, np.inf
    hs = np.empty(K)
    he = np.empty(K)
    # the gaps to the opponents along s depend on the longitudinal candidate only: computed
    # once per (j, opponent, step), not once per pair (the same operations on the same numbers)
    gap_s = np.empty((n_lon, n_opp, K))
    for j in range(n_lon):
        for o in range(n_opp):
            for k in range(K):
                ds = s[j, k] - pred_s[o, k]
                if closed:
                    ds = np.mod(ds + half_L, track_length) - half_L
                gap_s[j, o, k] = ds
    for i in range(n_lat):
        for j in range(n_lon):
            if not lon_ok[j]:
                continue
            # every step of the pair without an early exit: a loop without branches that
            # the compiler vectorises (the same operations on each step, so the same bits)
            bad = False
            for k in range(K):
                kr = kap_r[j, k]
                D, DD, DDD, SD, SDD = d[i, k], dd[i, k], ddd[i, k], sd[j, k], sdd[j, k]
                q = 1.0 - kr * D
                v_safe = max(SD, v_min)
                d1 = DD / v_safe
                d2 = (DDD - d1 * SDD) / v_safe**2
                tan_t = d1 / q
                cos_t = 1.0 / math.sqrt(1.0 + tan_t**2)
                kappa = ((d2 + kr * d1 * tan_t) * cos_t / q + kr) * cos_t / q
                speed2 = (SD * q) ** 2 + DD**2
                sin_t = abs(tan_t) * cos_t
                hs_k = 0.5 * (ego_l * cos_t + ego_w * sin_t)
                he_k = 0.5 * (ego_l * sin_t + ego_w * cos_t)
                hs[k] = hs_k
                he[k] = he_k
                kin = ((q > 0.0) & ((abs(kappa) <= kappa_max) | (SD < v_min))
                       & (speed2 * abs(kappa) <= a_lat_max))
                lane = (k == 0) | ((D + he_k <= wl[j, k] - lane_m)
                                   & (D - he_k >= -wr[j, k] + lane_m))
                bad |= ~(kin & lane)
            ok = not bad
            if not ok:
                continue
            n_feas += 1
            c_obs = 0.0
            if n_opp:
                for k in range(K):
                    dmin = np.inf
                    for o in range(n_opp):
                        ds = gap_s[j, o, k]
                        de = d[i, k] - pred_e[o, k]
                        if (abs(ds) < hs[k] + 0.5 * pred_len[o] + m_s
                                and abs(de) < he[k] + 0.5 * pred_wid[o] + m_e):
                            ok = False
                            break
                        dmin = min(dmin, ds * ds + de * de)
                    if not ok:
                        break
                    c_obs += 1.0 / max(math.sqrt(dmin), 1e-3)
                if not ok:
                    continue
            n_free += 1
            cost = c_lat[i] + c_lon[j] + k_obs * c_obs
            if cost < best:
                bi, bj, best = i, j, cost
    return n_feas, n_free, bi, bj, best


@njit(cache=True, error_model="numpy")   # a degenerate tangent: inf / nan, as in numpy
def road_curvature(s: np.ndarray, wrap_length: float, dseg: np.ndarray, h: float,
                   period: float, out: np.ndarray) -> None:
    """``out = road.curvature(wrap_s(s, wrap_length))`` of a Track (2-D ``s``, m) in one
    loop: ``wrap_s`` (``np.mod`` by ``wrap_length`` when >= 0), then
    ``UniformCubic.curvature`` on its derivative table ``dseg`` (n, 4, 2) with knot step
    ``h`` (m), taken modulo ``period`` (m; the spline's length on a closed Track, < 0 on an
    open one) — the same operations on the same numbers as the numpy path, so the same bits
    (tested)."""
    for i in range(s.shape[0]):
        for k in range(s.shape[1]):
            x = s[i, k]
            if wrap_length >= 0.0:
                x = np.mod(x, wrap_length)
            if period >= 0.0:
                x = np.mod(x, period)
            d1x, d1y, d2x, d2y = cubic_derivatives(dseg, h, x)
            out[i, k] = ((d1x * d2y - d1y * d2x)
                         / math.pow(math.sqrt(d1x * d1x + d1y * d1y), 3.0))


@njit(cache=True)
def road_widths(s: np.ndarray, wrap_length: float, closed: bool, length: float,
                s_w: np.ndarray, w_l: np.ndarray, dw_l: np.ndarray, w_r: np.ndarray,
                dw_r: np.ndarray, ds_w: np.ndarray, out_l: np.ndarray, out_r: np.ndarray
                ) -> None:
    """``out_l, out_r = Track.widths(wrap_s(s, wrap_length))`` (2-D ``s``, m) in one loop:
    ``wrap_s`` (``np.mod`` by ``wrap_length`` when >= 0), ``Track.wrap`` (modulo ``length``
    on a ``closed`` track, else clipped to ``[0, length]``), the data interval of ``s_w``
    holding it (``np.searchsorted(side="right") - 1``, ends clipped) and the linear
    interpolation there (``Track.width_tables``) — the same operations on the same numbers
    as the numpy path (tested)."""
    last = s_w.shape[0] - 2
    for a in range(s.shape[0]):
        for k in range(s.shape[1]):
            x = s[a, k]
            if wrap_length >= 0.0:
                x = np.mod(x, wrap_length)
            if closed:
                r = np.mod(x, length)
                x = 0.0 if r >= length else r
            else:
                x = min(max(x, 0.0), length)
            lo, hi = 0, s_w.shape[0]
            while lo < hi:
                mid = (lo + hi) >> 1
                if s_w[mid] <= x:
                    lo = mid + 1
                else:
                    hi = mid
            i = min(max(lo - 1, 0), last)
            f = (x - s_w[i]) / ds_w[i]
            out_l[a, k] = w_l[i] + f * dw_l[i]
            out_r[a, k] = w_r[i] + f * dw_r[i]


#: the longest row :func:`pairwise_sum` adds (numpy's ``PW_BLOCKSIZE``: above it numpy splits
#: the row in halves, recursively; a recursive numba function cannot be cached)
PAIRWISE_MAX = 128


@njit(cache=True)
def pairwise_sum(a: np.ndarray, lo: int, n: int) -> float:
    """``np.add.reduce`` of the contiguous ``a[lo:lo + n]`` (``n <= PAIRWISE_MAX``) in
    numpy's own order (its ``pairwise_sum``: a plain loop below 8 elements, else eight
    running sums over blocks of 8 with the rest added after them), so the same bits as
    ``a[lo:lo + n].sum()`` once added to numpy's starting value, its identity ``0.0``
    (``0.0 + pairwise_sum(...)``: only a ``-0.0`` sum differs without it; tested)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def separable_costs(d: np.ndarray, dd: np.ndarray, ddd: np.ndarray, dj: np.ndarray,
                    sd: np.ndarray, sdd: np.ndarray, sj: np.ndarray, v_road: np.ndarray,
                    w: np.ndarray, c_lat: np.ndarray, c_lon: np.ndarray,
                    lon_ok: np.ndarray) -> None:
    """The planner's separable costs and longitudinal check in one loop, with
    :meth:`~dartmpc.planning.frenet.FrenetPlanner.plan`'s numpy operations in their order
    (each ``(x**2).sum(1)`` as the squares' :func:`pairwise_sum`, the weighted terms added
    left to right): ``c_lat`` (n_lat,) ``= k_lat ((k_j Σdj² + k_a Σddd² + k_v Σdd²
    + k_d Σ(d - d_ref)²) dt)``, ``c_lon`` (n_lon,) ``= k_lon ((k_j Σsj² + k_a Σsdd²
    + k_v Σ(sd - v_road)²) dt)``, ``lon_ok`` (n_lon,) ``= all |sdd| <= a_lon_max and all
    sd >= -1e-6``. ``w`` = ``(k_j, k_a, k_v, k_d, dt, k_lat, k_lon, a_lon_max, d_ref)``;
    rows (.., K) contiguous, ``K <= PAIRWISE_MAX``. The same bits as the numpy path
    (tested)."""
    k_j, k_a, k_v, k_d, dt, k_lat, k_lon, a_max, d_ref = (
        w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7], w[8])
    K = d.shape[1]
    sq = np.empty(K)
    for i in range(d.shape[0]):
        for k in range(K):
            sq[k] = dj[i, k] * dj[i, k]
        c = k_j * (0.0 + pairwise_sum(sq, 0, K))
        for k in range(K):
            sq[k] = ddd[i, k] * ddd[i, k]
        c = c + k_a * (0.0 + pairwise_sum(sq, 0, K))
        for k in range(K):
            sq[k] = dd[i, k] * dd[i, k]
        c = c + k_v * (0.0 + pairwise_sum(sq, 0, K))
        for k in range(K):
            x = d[i, k] - d_ref
            sq[k] = x * x
        c_lat[i] = k_lat * ((c + k_d * (0.0 + pairwise_sum(sq, 0, K))) * dt)
    for j in range(sd.shape[0]):
        for k in range(K):
            sq[k] = sj[j, k] * sj[j, k]
        c = k_j * (0.0 + pairwise_sum(sq, 0, K))
        for k in range(K):
            sq[k] = sdd[j, k] * sdd[j, k]
        c = c + k_a * (0.0 + pairwise_sum(sq, 0, K))
        ok = True
        for k in range(K):
            x = sd[j, k] - v_road[j, k]
            sq[k] = x * x
            ok = ok & (abs(sdd[j, k]) <= a_max) & (sd[j, k] >= -1e-6)
        c_lon[j] = k_lon * ((c + k_v * (0.0 + pairwise_sum(sq, 0, K))) * dt)
        lon_ok[j] = ok
