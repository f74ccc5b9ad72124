"""Minimum-curvature racing line (Heilmeier et al. 2020) and its velocity profile.

The line is the centre line shifted by ``alpha_i`` along its left normals ``n_i``:
``r_i = p_i + alpha_i n_i`` (world frame, m; alpha > 0 to the left). We minimise the discrete
``integral kappa^2 ds = sum_i kappa_i^2 h_i`` with ``kappa_i`` the curvature of the closed
polyline by periodic central differences (a three-point stencil, so the Jacobian of kappa with
respect to alpha is periodic tridiagonal) subject to the box
``alpha_i in [-w_right,i + w_veh/2 + margin, w_left,i - w_veh/2 - margin]``.

Each iteration is a Gauss-Newton step: kappa linearised around the current line,
``kappa ~ kappa_0 + J dalpha``, gives the sparse (periodic pentadiagonal) QP
``min dalpha^T J^T H J dalpha + 2 kappa_0^T H J dalpha`` over the box, solved with OSQP; a
backtracking step on the true cost keeps every iterate improving. It stops when the step is below
``tol`` (1 mm by default). Unlike a single linearisation around the centre line (TUM's
``opt_min_curv``), the converged line is optimal for the curvature of the shifted line itself.

On a :class:`Track` the box of each reference point is found along that point's own normal
(root of the Frenet clearance, vectorised secant), and the returned line is verified with the
track's Frenet frame: where it comes closer than the asked clearance, the bounds of the nearest
optimisation points are tightened by the deficit and the problem re-solved.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline, splev, splprep
from scipy.spatial import cKDTree

from dartmpc.errors import ConfigError, SolverError, TrackError
from dartmpc.planning.velocity import AccelLimits, velocity_profile
from dartmpc.track import Track
from dartmpc.validate import check_number
from dartmpc.vehicle.params import RACE_CAR, VehicleParams

# --- array-level geometry --------------------------------------------------------------------


def _periodic_spline(xy: NDArray) -> tuple[CubicSpline, float]:
    """Periodic interpolating cubic spline through closed points (chord-length parameter, m)."""
    closed_xy = np.vstack([xy, xy[:1]])
    t = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed_xy, axis=0), axis=1))]
    return CubicSpline(t, closed_xy, bc_type="periodic"), float(t[-1])


def _arc_length_samples(
    curve, t_end: float, ds: float, dense: float = 0.25
) -> tuple[NDArray, float]:
    """Parameter values of ``curve`` at uniform arc length (spacing close to ``ds``, m) and the
    curve's length (m)."""
    t = np.linspace(0.0, t_end, max(int(np.ceil(t_end / dense)), 16) + 1)
    pts = curve(t)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    n = max(round(float(s[-1]) / ds), 8)
    return np.interp(np.arange(n) * s[-1] / n, s, t), float(s[-1])


def resample_closed(xy: ArrayLike, ds: float) -> NDArray[np.float64]:
    """Closed line (n, 2) resampled at uniform arc length ``ds`` (m) along its periodic
    interpolating cubic spline; the first point is kept, the result is not repeated at the end."""
    xy = np.asarray(xy, dtype=float)
    spline, t_end = _periodic_spline(xy)
    t, _ = _arc_length_samples(spline, t_end, ds)
    return spline(t)


def spline_curvature(xy: ArrayLike) -> tuple[NDArray, NDArray, NDArray, float]:
    """Arc length s (m), heading psi (rad) and curvature kappa (1/m) at the points of a closed
    line from its periodic interpolating cubic spline, and the lap length (m)."""
    xy = np.asarray(xy, dtype=float)
    spline, t_end = _periodic_spline(xy)
    t = spline.x[:-1]
    d1, d2 = spline(t, 1), spline(t, 2)
    speed = np.linalg.norm(d1, axis=1)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
    psi = np.arctan2(d1[:, 1], d1[:, 0])
    # arc length of the spline itself (finer than the chords)
    tt = np.linspace(0.0, t_end, 8 * len(t) + 1)
    seg = np.linalg.norm(np.diff(spline(tt), axis=0), axis=1)
    s_dense = np.r_[0.0, np.cumsum(seg)]
    s = np.interp(t, tt, s_dense)
    return s, psi, kappa, float(s_dense[-1])


def curvature_cost(xy: ArrayLike, ds: float = 2.0) -> float:
    """``integral kappa^2 ds`` (1/m) of a closed line, evaluated the same way for any input:
    periodic interpolating spline -> uniform resampling at ``ds`` (m) -> periodic spline through
    the samples -> kappa at the samples -> sum kappa^2 * ds."""
    pts = resample_closed(xy, ds)
    s, _, kappa, length = spline_curvature(pts)
    h = np.diff(np.r_[s, length])
    return float(np.sum(kappa**2 * h))


def smooth_closed_centerline(
    xy: ArrayLike, ds: float, smoothing: float = 0.1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Smooth a closed centre line (n, 2) with a periodic smoothing spline and resample it at
    uniform arc length ``ds`` (m).

    ``smoothing`` is the allowed RMS deviation from the input points (m). Returns the points
    (N, 2) and their unit left normals (N, 2).
    """
    xy = np.asarray(xy, dtype=float)
    closed_xy = np.vstack([xy, xy[:1]])
    u = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed_xy, axis=0), axis=1))]
    tck, _ = splprep(closed_xy.T, u=u, s=len(xy) * smoothing**2, per=1, k=3)

    def curve(t: NDArray, der: int = 0) -> NDArray:
        return np.column_stack(splev(t, tck, der=der))

    t, _ = _arc_length_samples(curve, u[-1], ds)
    tangent = curve(t, 1)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return curve(t), np.column_stack([-tangent[:, 1], tangent[:, 0]])


# --- the optimiser ---------------------------------------------------------------------------


def _curvature_and_jacobian(
    p: NDArray, n: NDArray, alpha: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Periodic central-difference curvature of r = p + alpha n, local spacing h (m) and the
    three Jacobian bands d kappa_i / d alpha_{i-1}, d alpha_i, d alpha_{i+1}, stacked (3, N)."""
    r = p + alpha[:, None] * n
    r_next, r_prev = np.roll(r, -1, axis=0), np.roll(r, 1, axis=0)
    d = 0.5 * (r_next - r_prev)
    dd = r_next - 2.0 * r + r_prev
    h = np.linalg.norm(d, axis=1)
    cross = d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]
    kappa = cross / h**3
    # d kappa / d d  and  d kappa / d dd
    g_d = np.column_stack([dd[:, 1], -dd[:, 0]]) / h[:, None] ** 3 - 3.0 * (
        cross / h**5
    )[:, None] * d
    g_dd = np.column_stack([-d[:, 1], d[:, 0]]) / h[:, None] ** 3
    n_next, n_prev = np.roll(n, -1, axis=0), np.roll(n, 1, axis=0)
    band_prev = np.sum((-0.5 * g_d + g_dd) * n_prev, axis=1)
    band_mid = np.sum(-2.0 * g_dd * n, axis=1)
    band_next = np.sum((0.5 * g_d + g_dd) * n_next, axis=1)
    return kappa, h, np.vstack([band_prev, band_mid, band_next])


_USABLE = (
    osqp.SolverStatus.OSQP_SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
)


@dataclass(frozen=True, eq=False)
class MinCurvatureResult:
    """Solution of :func:`min_curvature_offsets`."""

    alpha: NDArray[np.float64]  # lateral shifts along the normals (m, + left)
    cost: float  # sum kappa_i^2 h_i of the final line (1/m)
    iterations: int  # Gauss-Newton iterations (QP solves)
    last_step: float  # max |alpha change| of the last iteration (m)


def min_curvature_offsets(
    p: ArrayLike,
    normals: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    tol: float = 1e-3,
    max_iter: int = 30,
    rtol: float = 1e-5,
    eps: float = 1e-5,
    qp_iter: int = 4000,
    alpha0: ArrayLike | None = None,
) -> MinCurvatureResult:
    """Shifts ``alpha`` (m) of a closed line's points ``p`` (N, 2) along unit ``normals`` (N, 2)
    minimising ``integral kappa^2 ds`` subject to ``lower <= alpha <= upper`` (m, each (N,)).

    Sequential sparse QP (Gauss-Newton with backtracking, OSQP with tolerance ``eps`` on the
    normalised QP, at most ``qp_iter`` ADMM iterations per QP: an unfinished QP still gives a
    descent direction, which the backtracking on the true cost checks) until the step is < ``tol`` (m) or the cost improves by less than ``rtol``
    (relative); the iteration starts from ``alpha0`` (default 0, clipped to the box). The curvature cost is nearly flat along smooth low-frequency shifts, so the
    cost criterion is the one that usually ends the iteration.
    Raises :class:`TrackError` if ``lower > upper`` somewhere, :class:`SolverError` if OSQP fails.
    """
    p = np.asarray(p, dtype=float)
    nrm = np.asarray(normals, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    N = len(p)
    if N < 8 or p.shape != (N, 2) or nrm.shape != (N, 2) or lo.shape != (N,) or hi.shape != (N,):
        raise TrackError("min_curvature_offsets needs >= 8 points with matching normals/bounds")
    if np.any(lo > hi):
        i = int(np.argmax(lo - hi))
        raise TrackError(
            f"track too narrow for the vehicle at point {i}: allowed shift [{lo[i]:.2f}, "
            f"{hi[i]:.2f}] m is empty (reduce w_veh or margin)"
        )
    idx = np.arange(N)
    cols = np.vstack([(idx - 1) % N, idx, (idx + 1) % N])  # (3, N): column of each band entry
    # P = sum_k h_k v_k v_k^T with v_k on columns cols[:, k]; fixed sparsity, upper triangle
    a_i = np.repeat(cols, 3, axis=0)  # (9, N)
    a_j = np.tile(cols, (3, 1))
    upper_mask = a_i <= a_j
    # slot of each (band, point) contribution in the CSC data of P (duplicates share a slot)
    slot_of = sp.csc_matrix(
        (np.ones(upper_mask.sum()), (a_i[upper_mask], a_j[upper_mask])), shape=(N, N)
    )
    slot_of.data = np.arange(slot_of.nnz, dtype=float)
    slots = np.asarray(slot_of[a_i[upper_mask], a_j[upper_mask]]).ravel().astype(int)

    def assemble(h: NDArray, bands: NDArray) -> tuple[NDArray, float]:
        prod = (np.repeat(bands, 3, axis=0) * np.tile(bands, (3, 1)) * h)[upper_mask]
        data = np.bincount(slots, weights=2.0 * prod, minlength=slot_of.nnz)
        return data, 1.0 / float(np.mean(data[data > 0]))

    def cost_of(a: NDArray) -> float:
        kappa, h, _ = _curvature_and_jacobian(p, nrm, a)
        return float(np.sum(kappa**2 * h))

    alpha = np.clip(np.zeros(N) if alpha0 is None else np.asarray(alpha0, dtype=float), lo, hi)
    solver = None
    cost = cost_of(alpha)
    it, step = 0, np.inf
    eye = sp.identity(N, format="csc")
    diag = slot_of.indices == np.repeat(np.arange(N), np.diff(slot_of.indptr))
    for it in range(1, max_iter + 1):
        kappa, h, bands = _curvature_and_jacobian(p, nrm, alpha)
        pdata, scale = assemble(h, bands)
        pdata = scale * pdata
        pdata = pdata + 1e-9 * diag
        # q = 2 J^T H kappa
        hk = 2.0 * h * kappa
        q = scale * np.bincount(cols.ravel(), weights=(bands * hk).ravel(), minlength=N)
        l_box, u_box = lo - alpha, hi - alpha
        if solver is None:
            P = sp.csc_matrix((pdata, slot_of.indices, slot_of.indptr), shape=(N, N))
            solver = osqp.OSQP()
            solver.setup(
                P, q, eye, l_box, u_box, verbose=False, eps_abs=eps, eps_rel=eps,
                polishing=True, max_iter=qp_iter,
            )
        else:
            solver.update(Px=pdata, q=q, l=l_box, u=u_box)
            solver.warm_start(x=np.zeros(N), y=res.y)  # noqa: F821 (previous iteration)
        res = solver.solve(raise_error=False)

        if res.info.status_val not in _USABLE or res.x is None or not np.all(np.isfinite(res.x)):
            raise SolverError(f"OSQP failed on the racing-line QP: {res.info.status}")
        delta = np.clip(res.x, l_box, u_box)
        t = 1.0
        while True:
            trial = alpha + t * delta
            trial_cost = cost_of(trial)
            if trial_cost <= cost or t < 1e-3:
                break
            t *= 0.5
        step = float(np.max(np.abs(t * delta)))
        gain = cost - trial_cost
        if gain >= 0:
            alpha, cost = trial, trial_cost
        if step < tol or gain < rtol * cost:
            break
    return MinCurvatureResult(alpha=alpha, cost=cost, iterations=it, last_step=step)


# --- racing line on a Track -------------------------------------------------------------------


def _clearances(track: Track, xy: NDArray) -> tuple[NDArray, NDArray]:
    """Distances (m) of points ``xy`` (n, 2) to the left and right boundaries, measured in the
    track's Frenet frame (``width_left(s) - e`` and ``width_right(s) + e`` at the foot point)."""
    s_c, e = track.to_frenet(xy)
    return track.width_left(s_c) - e, track.width_right(s_c) + e


def _corridor(
    track: Track, p: NDArray, nrm: NDArray, clearance: float, *, tol: float = 1e-4,
    max_iter: int = 12,
) -> tuple[NDArray, NDArray]:
    """Allowed shifts [lower, upper] (m) of points ``p`` (N, 2) along their own unit normals
    ``nrm`` (N, 2) that keep ``clearance`` (m) to the boundaries in the track's Frenet frame.

    Each bound is the root of ``g(alpha) = clearance_to_that_side(p + alpha n) - clearance``,
    found by a safeguarded secant iteration for all points at once (vectorised
    :meth:`Track.to_frenet`), started from the first-order guess that treats ``n`` as parallel to
    the centre line's normal — which is wrong in hairpins, where the reference's normal leaves
    the centre line at an angle and ``e`` grows slower (or, inside, faster) than ``alpha``.
    """
    left0, right0 = _clearances(track, p)
    bounds = []
    for side, sign, g0 in ((0, 1.0, left0), (1, -1.0, right0)):
        # alpha measured towards this side: a = sign * alpha, g decreasing in a
        a_prev, g_prev = np.zeros(len(p)), g0 - clearance
        a = a_prev + g_prev
        for _ in range(max_iter):
            g = _clearances(track, p + (sign * a)[:, None] * nrm)[side] - clearance
            if np.max(np.abs(g)) < tol:
                break
            da = a - a_prev
            slope = np.where(np.abs(da) > 1e-9, -(g - g_prev) / np.where(da == 0, 1, da), 1.0)
            a_prev, g_prev = a, g
            a = a + g / np.clip(slope, 0.2, 5.0)
        bounds.append(sign * a)
    return bounds[1], bounds[0]


def _enforce_clearance(
    track: Track, p: NDArray, nrm: NDArray, lo: NDArray, hi: NDArray, alpha: NDArray,
    clearance: float, ds: float, *, tol: float = 1e-3, rounds: int = 10,
) -> NDArray:
    """The final line ``p + alpha n`` resampled at ``ds`` (m) as returned to the user, (n, 2).

    Its spline is checked with the track's Frenet frame every ``ds / 5`` (so the check does not
    depend on where the samples fall): where it comes closer than ``clearance - tol`` (m) to a
    boundary, that side's bound (``lo``/``hi``, updated in place) of the four nearest
    optimisation points is moved to the deficit inside their current shift and the problem is
    re-solved from the current shifts, at most ``rounds`` times. Raises :class:`SolverError` if
    the line still comes more than 1 cm too close."""
    N = len(p)
    for k in range(rounds + 1):
        line = p + alpha[:, None] * nrm
        dense = resample_closed(line, 0.2 * ds)
        left, right = _clearances(track, dense)
        deficit_l, deficit_r = clearance - left, clearance - right
        bad = (deficit_l > tol) | (deficit_r > tol)
        if not bad.any() or k == rounds:
            break
        _, near = cKDTree(line).query(dense[bad], k=4)
        for deficit, bound, sign in ((deficit_l[bad], hi, -1.0), (deficit_r[bad], lo, 1.0)):
            over = deficit > 0
            cut = np.zeros(N)
            for col in range(near.shape[1]):
                np.maximum.at(cut, near[over, col], deficit[over] + 0.5 * tol)
            moved = cut > 0  # the bound moves to `deficit` inside the point's current shift
            bound[moved] = sign * np.maximum(sign * bound[moved], sign * alpha[moved] + cut[moved])
        empty = lo > hi  # too narrow for the clearance along this normal: keep the middle
        lo[empty] = hi[empty] = 0.5 * (lo[empty] + hi[empty])
        alpha = min_curvature_offsets(p, nrm, lo, hi, alpha0=alpha).alpha
    worst = float(max(deficit_l.max(), deficit_r.max()))
    if worst > 0.01:
        raise SolverError(
            f"racing line comes {worst:.3f} m closer to the edge than the asked {clearance:.2f} m "
            f"after {rounds} corrections"
        )
    return resample_closed(line, ds)


@dataclass(frozen=True, eq=False)
class RacingLine:
    """A racing line with its velocity profile, sampled at uniform arc length of the line.

    ``s`` arc length along the line (m, from the point nearest the track's s = 0), ``x, y``
    world position (m), ``psi`` heading (rad), ``kappa`` curvature (1/m, > 0 left), ``vx`` speed
    (m/s), ``ax`` longitudinal acceleration (m/s^2), ``alpha`` lateral offset from the track's
    centre line (m, + left); ``lap_time`` (s) to drive the line once (open roads: end to end),
    ``curvature_cost`` = integral kappa^2 ds (1/m, :func:`curvature_cost` for closed lines),
    ``length`` (m) of the line.
    """

    track: Track
    s: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    psi: NDArray[np.float64]
    kappa: NDArray[np.float64]
    vx: NDArray[np.float64]
    ax: NDArray[np.float64]
    alpha: NDArray[np.float64]
    lap_time: float
    curvature_cost: float
    length: float

    @property
    def xy(self) -> NDArray[np.float64]:
        """Line points (n, 2), m."""
        return np.column_stack([self.x, self.y])

    def as_reference(self) -> Track:
        """The line as a :class:`Track` whose widths are the distances from the line to the
        circuit's boundaries (m), for controllers that measure e1 from the racing line."""
        s_c, e = self.track.to_frenet(self.xy)
        w_l = np.maximum(self.track.width_left(s_c) - e, 0.05)
        w_r = np.maximum(self.track.width_right(s_c) + e, 0.05)
        return Track.from_centerline(
            f"{self.track.name}-raceline", self.xy, w_r, w_l, closed=self.track.closed,
            source=self.track.source,
        )

    def speed_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """Velocity profile (m/s) at arc length ``s`` of the line (wrapped on closed lines)."""
        s = np.asarray(s, dtype=float)
        if self.track.closed:
            return np.interp(np.mod(s, self.length), np.r_[self.s, self.length],
                             np.r_[self.vx, self.vx[0]])
        return np.interp(s, self.s, self.vx)


def compute_racing_line(
    track: Track,
    *,
    vehicle: VehicleParams | None = None,
    limits: AccelLimits | None = None,
    ds: float = 2.5,
    w_veh: float = 2.0,
    margin: float = 0.5,
    smoothing: float = 5.0,
    passes: int = 3,
    lane_offset: float = 0.0,
    target_speed: float | None = None,
) -> RacingLine:
    """Minimum-curvature racing line of a closed circuit with its velocity profile.

    The centre line is sampled every 1 m, smoothed (``smoothing`` m RMS; in hairpins the
    smoothed reference may cut across the infield, which the corridor search along each
    point's own normal handles) and resampled at ``ds`` (m); the shifts keep
    ``w_veh / 2 + margin`` (m) to both boundaries, measured in the track's Frenet frame. The
    corridor of every reference point is found along its own normal, and the final line is
    checked point by point (bounds tightened and re-solved where it comes closer). ``passes``
    rounds with a continuation on the reference: after each optimisation the line itself,
    smoothed again with a five times smaller tolerance (the last reference: interpolated, not
    smoothed) and resampled uniformly, becomes the reference for the next. Starting from a
    strongly smoothed reference keeps its normals from crossing in hairpins, where a reference
    near the centre line leads to poorer local optima (the line swinging wide round the
    outside); re-referencing removes the first-order error of shifting along fixed normals.

    Open roads are not optimised: the line is the centre line shifted by ``lane_offset`` (m,
    + left) and the speed is ``target_speed`` (m/s, default the vehicle's v_max), lowered only
    where the curvature requires it (flying start, no stop at the end).

    Speed limits come from ``limits`` or else from ``vehicle`` (default RACE_CAR) with each
    axle's friction ellipse (``AccelLimits.from_vehicle(vehicle, axles=True)``): the profile
    asks no more drive or brake force of an axle than its share of the corner leaves.
    Raises :class:`TrackError` if the track is too narrow for ``w_veh + 2 margin``.
    """
    if limits is None:
        if vehicle is None:
            vehicle = RACE_CAR
        limits = AccelLimits.from_vehicle(vehicle, axles=True)
    for name, v in (("w_veh", w_veh), ("margin", margin), ("ds", ds), ("smoothing", smoothing)):
        check_number(v, f"racing line: {name} (m)", lo=0.0, hi=100.0)
    if ds <= 0 or w_veh < 0 or margin < 0 or smoothing < 0 or passes < 1:
        raise ConfigError(
            "compute_racing_line needs ds > 0, w_veh >= 0, margin >= 0, smoothing >= 0, passes >= 1"
        )
    if target_speed is not None:
        limits = replace(limits, v_max=min(limits.v_max, float(target_speed)))
    if not track.closed:
        return _lane_line(track, limits, ds, lane_offset)
    clearance = 0.5 * w_veh + margin
    sigma = smoothing
    p, nrm = smooth_closed_centerline(
        track.position(np.arange(0.0, track.length, min(1.0, ds))), ds, sigma
    )
    for k in range(passes):
        lo, hi = _corridor(track, p, nrm, clearance)
        if np.any(lo > hi):
            i = int(np.argmax(lo - hi))
            raise TrackError(
                f"track too narrow for the vehicle near s = {float(track.to_frenet(p[i])[0]):.0f}"
                f" m: w_veh + 2 margin = {2 * clearance:.2f} m does not fit (reduce w_veh or margin)"
            )
        res = min_curvature_offsets(p, nrm, lo, hi)
        if k < passes - 1:
            sigma = sigma / 5.0 if k < passes - 2 else 0.0
            p, nrm = smooth_closed_centerline(p + res.alpha[:, None] * nrm, ds, sigma)
    xy = _enforce_clearance(track, p, nrm, lo, hi, res.alpha, clearance, ds)
    s, psi, kappa, length = spline_curvature(xy)
    prof = velocity_profile(s, kappa, limits, closed=True, length=length)
    _, alpha = track.to_frenet(xy)
    h = np.diff(np.r_[s, length])
    return RacingLine(track=track, s=s, x=xy[:, 0], y=xy[:, 1], psi=psi, kappa=kappa,
                      vx=prof.vx, ax=prof.ax, alpha=alpha, lap_time=prof.lap_time,
                      curvature_cost=float(np.sum(kappa**2 * h)), length=length)


def _lane_line(track: Track, limits: AccelLimits, ds: float, offset: float) -> RacingLine:
    """Open road: the centre line shifted by ``offset`` (m) with its velocity profile."""
    n = max(int(np.ceil(track.length / ds)), 2)
    s_c = np.linspace(0.0, track.length, n + 1)
    if np.any(offset > track.width_left(s_c)) or np.any(-offset > track.width_right(s_c)):
        raise ConfigError(f"lane_offset {offset} m leaves the road")
    xy = track.to_cartesian(s_c, np.full_like(s_c, offset))
    k_c = track.curvature(s_c)
    kappa = k_c / (1.0 - k_c * offset)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    prof = velocity_profile(s, kappa, limits, closed=False)
    cost = float(np.sum(0.5 * (kappa[1:] ** 2 + kappa[:-1] ** 2) * np.diff(s)))
    return RacingLine(track=track, s=s, x=xy[:, 0], y=xy[:, 1], psi=track.heading(s_c),
                      kappa=kappa, vx=prof.vx, ax=prof.ax, alpha=np.full_like(s, offset),
                      lap_time=prof.lap_time, curvature_cost=cost, length=float(s[-1]))
