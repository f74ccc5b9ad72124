"""Sampling Frenet-frame motion planner (Werling et al. 2010; paper eq. "frenet_planner_cost").

Frame: (s, d) of the reference line (the racing line), s arc length (m), d = e1 lateral offset
(m, + left). Times in s, relative to the planning instant.

Candidates are the product of
- lateral quintics d(t): (d0, d0', d0'') -> (d_T, 0, 0) in T_lat, held at d_T afterwards, over a
  grid of end offsets inside the lane (bounds minus the vehicle's half width and a margin) and
  a set of durations; and
- longitudinal quartics s(t): (s0, s0', s0'') -> (v_T, 0) in T_lon, at constant speed v_T
  afterwards, over target speeds (fractions of the reference speed, plus the current speed).

Cost (smaller is better), integrals over the planning horizon:
    C = k_lat C_lat + k_lon C_lon + k_obs C_obs
    C_lat = k_j ∫d'''² + k_a ∫d''² + k_v ∫d'² + k_d ∫(d - d_ref)²
    C_lon = k_j ∫s'''² + k_a ∫s''² + k_v ∫(s' - v_ref(s))²
    C_obs = Σ_k 1 / dist_k  (centre distance to the nearest predicted opponent at step k)
The paper prints C_lat/C_lon with linear derivative terms; we use their squared integrals as in
Werling et al., the speed term as the deficit from the reference speed profile, and add the
deviation-from-reference-offset term. Candidates violating max longitudinal acceleration, max
curvature (path curvature from the reference curvature), max lateral acceleration, the lane
bounds or reversing are discarded; so are candidates whose footprint (rotated by its heading
relative to the reference, inflated by margins) overlaps a predicted opponent's box at any
step. If nothing is left, a defined braking plan is returned with ``no_free_candidate=True``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.compiled import kernel_module
from dartmpc.errors import ConfigError
from dartmpc.planning.prediction import (
    OpponentLike,
    Prediction,
    Predictor,
    predict_constant_velocity,
    signed_gap,
    wrap_s,
)
from dartmpc.track.track import lane_widths

FloatArray = NDArray[np.float64]


@lru_cache(maxsize=1)
def _compiled_candidates() -> Callable[..., tuple] | None:
    """:func:`dartmpc.planning.kernels.best_candidate`, or None without numba (extra
    ``fast``; ``DARTMPC_NO_NUMBA=1`` forces the numpy path)."""
    kernels = kernel_module("dartmpc.planning.kernels")
    return None if kernels is None else kernels.best_candidate


@lru_cache(maxsize=1)   # looked up several times a cycle (the import machinery: ~10 µs)
def compiled_road() -> tuple[Callable[..., None], Callable[..., None]] | None:
    """The compiled road look-ups ``(road_curvature, road_widths)`` of
    :mod:`dartmpc.planning.kernels` (a Track's curvature, 1/m, and lane widths, m, at arc
    lengths s, m: ``Track.curvature``'s / ``Track.widths``' arithmetic bit for bit), or None
    without numba (extra ``fast``; ``DARTMPC_NO_NUMBA=1`` forces the numpy path). Used by the
    planner, Plan A's QP and the guard's QP."""
    kernels = kernel_module("dartmpc.planning.kernels")
    return None if kernels is None else (kernels.road_curvature, kernels.road_widths)


@lru_cache(maxsize=1)
def _compiled_costs() -> Callable[..., None] | None:
    """:func:`dartmpc.planning.kernels.separable_costs`, or None without numba (as
    :func:`_compiled_candidates`)."""
    kernels = kernel_module("dartmpc.planning.kernels")
    return None if kernels is None else kernels.separable_costs


@lru_cache(maxsize=1)
def _warm_up_candidates() -> None:
    """Compile (or load from numba's cache) the candidate kernel when a planner is built, not
    in the first planning cycle (whose wall-clock time may be its computation delay)."""
    kernel = _compiled_candidates()
    if kernel is not None:
        a, b = np.zeros((1, 2)), np.ones((1, 2))
        kernel(a, a, a, a, b, a, a, b, b, np.ones(1, dtype=bool), np.zeros(1), np.zeros(1),
               np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(9), -1.0)
    costs = _compiled_costs()
    if costs is not None:
        z, one = np.zeros((1, 2)), np.ones(1)
        costs(z, z, z, z, z, z, z, z, np.zeros(9), one.copy(), one.copy(),
              np.ones(1, dtype=bool))
    road = compiled_road()
    if road is not None:
        curvature, widths = road
        z, one = np.zeros((1, 1)), np.ones(2)
        curvature(z, 1.0, np.ones((1, 4, 2)), 1.0, 1.0, np.empty((1, 1)))
        widths(z, 1.0, True, 1.0, np.array([0.0, 1.0]), one, one, one, one, one,
               np.empty((1, 1)), np.empty((1, 1)))


def _unique(a: FloatArray) -> FloatArray:
    """``np.unique(a)`` of a 1-D float array: its ``_unique1d`` steps (sort, keep the first
    of each run of equal values) without its generic wrapping; NaNs go to ``np.unique``
    itself (it collapses them)."""
    a = np.sort(a)
    if a.size == 0 or np.isnan(a[-1]):
        return np.unique(a)
    keep = np.empty(a.shape, dtype=bool)
    keep[0] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


@lru_cache(maxsize=64)
def _floats(values: tuple[float, ...]) -> FloatArray:
    """``np.asarray(values, float)`` of a parameter tuple, built once (read-only)."""
    a = np.asarray(values, dtype=float)
    a.setflags(write=False)
    return a


@lru_cache(maxsize=8)
def _steps(n: int) -> FloatArray:
    """``np.arange(n, dtype=float)`` (read-only), :func:`_linspace`'s sample numbers."""
    a = np.arange(n, dtype=float)
    a.setflags(write=False)
    return a


def _linspace(lo: float, hi: float, n: int) -> FloatArray:
    """``np.linspace(lo, hi, n)`` of two floats: its operations (``arange(n) * step + lo``,
    the end set to ``hi``; ``/ (n - 1) * delta`` where the step underflows to 0) without its
    generic wrapping; ``n < 2`` goes to ``np.linspace`` itself."""
    if n < 2:
        return np.linspace(lo, hi, n)
    delta = float(hi) - float(lo)
    step = delta / (n - 1)
    y = _steps(n) / (n - 1) * delta if step == 0 else _steps(n) * step
    y += lo
    y[-1] = hi
    return y


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip(x, lo, hi)`` of floats (``lo <= hi``): ``x`` itself strictly inside, else
    ``np.clip`` (its own handling of the ends, signed zeros and NaN)."""
    if lo < x < hi:
        return x
    return float(np.clip(x, lo, hi))


def _grid(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(np.repeat(a, b.size), np.tile(b, a.size))``: every ``(a_i, b_j)`` pair, ``i``
    major (the candidates' order)."""
    return np.repeat(a, b.size), np.broadcast_to(b, (a.size, b.size)).reshape(-1)


_PAIRWISE_MAX = 128   # dartmpc.planning.kernels.PAIRWISE_MAX (numpy's PW_BLOCKSIZE)
_V_MIN = 1.0  # speed floor (m/s) below which path curvature is not checked (Werling low speed)


class Road(Protocol):
    """What the planner needs of the reference line; a ``dartmpc.track.Track`` satisfies it."""

    def curvature(self, s: ArrayLike) -> FloatArray: ...  # 1/m, > 0 turns left
    def width_left(self, s: ArrayLike) -> FloatArray: ...  # reference -> left bound (m, > 0)
    def width_right(self, s: ArrayLike) -> FloatArray: ...  # reference -> right bound (m, > 0)


@dataclass(frozen=True)
class UniformLane:
    """A reference line of constant curvature (1/m) and constant widths (m) to either side."""

    left: float
    right: float
    kappa: float = 0.0

    def curvature(self, s: ArrayLike) -> FloatArray:
        return np.full(np.shape(s), self.kappa, dtype=float)

    def width_left(self, s: ArrayLike) -> FloatArray:
        return np.full(np.shape(s), self.left, dtype=float)

    def width_right(self, s: ArrayLike) -> FloatArray:
        return np.full(np.shape(s), self.right, dtype=float)


@dataclass(frozen=True)
class FrenetState:
    """Ego state in the Frenet frame: s (m), s' (m/s), s'' (m/s²), d = e1 (m), d', d''."""

    s: float
    s_d: float
    s_dd: float = 0.0
    d: float = 0.0
    d_d: float = 0.0
    d_dd: float = 0.0


@dataclass(frozen=True)
class FrenetPlannerParams:
    """Sampling grid, cost weights, limits and footprint of the Frenet planner (SI units)."""

    dt: float = 0.1  # step of the planned trajectory (s)
    horizon: float = 4.0  # planning horizon (s)
    lat_durations: tuple[float, ...] = (1.5, 2.5, 3.5)  # T_lat samples (s)
    n_offsets: int = 9  # end-offset samples across the lane (plus d_ref itself)
    lon_durations: tuple[float, ...] = (2.0, 4.0)  # T_lon samples (s)
    speed_factors: tuple[float, ...] = (0.0, 0.4, 0.7, 0.85, 1.0, 1.1)  # v_T / v_ref(s0)
    d_ref: float = 0.0  # preferred lateral offset from the reference (m)
    k_lat: float = 1.0
    k_lon: float = 1.0
    k_obs: float = 2.0
    k_j: float = 0.05  # jerk weight (per (m/s³)² s)
    k_a: float = 0.1  # acceleration weight
    k_v: float = 0.2  # velocity weight (lateral rate / speed deficit)
    k_d: float = 1.0  # deviation from d_ref (per m² s)
    a_lon_max: float = 10.0  # max |s''| (m/s²)
    a_lat_max: float = 12.0  # max lateral acceleration v² |kappa| (m/s²)
    kappa_max: float = 0.2  # max |path curvature| (1/m)
    ego_length: float = 4.6  # footprint (m)
    ego_width: float = 2.0
    margin_s: float = 1.0  # extra longitudinal clearance to opponents (m)
    margin_e: float = 0.3  # extra lateral clearance to opponents (m)
    lane_margin: float = 0.1  # clearance of the footprint to the lane bounds (m)
    brake_decel: float = 8.0  # deceleration of the fallback braking plan (m/s²)

    def __post_init__(self) -> None:
        if self.dt <= 0 or self.horizon < self.dt:
            raise ConfigError("planner needs dt > 0 and horizon >= dt")
        if not self.lat_durations or min(self.lat_durations) <= 0:
            raise ConfigError("planner lat_durations must be positive")
        if not self.lon_durations or min(self.lon_durations) <= 0:
            raise ConfigError("planner lon_durations must be positive")
        if self.n_offsets < 1 or not self.speed_factors or min(self.speed_factors) < 0:
            raise ConfigError("planner needs n_offsets >= 1 and non-negative speed factors")
        if self.brake_decel <= 0:
            raise ConfigError("planner brake_decel must be positive")


@dataclass(frozen=True)
class FrenetPlan:
    """The chosen trajectory on the planner's time grid (arrays of shape (K,)).

    ``s`` is unwrapped (continues past L on a closed track); ``e1_ref`` / ``v_ref`` accept any s
    (wrapped or not) and interpolate the plan as the MPC's reference."""

    t: FloatArray  # s
    s: FloatArray  # m, unwrapped from the start s
    d: FloatArray  # m (e1)
    s_d: FloatArray  # m/s
    d_d: FloatArray  # m/s
    s_dd: FloatArray  # m/s²
    d_dd: FloatArray  # m/s²
    cost: float
    no_free_candidate: bool  # True: nothing feasible and collision-free, braking plan instead
    reason: str  # "ok", "collision" (feasible ones all collide) or "infeasible"
    target_offset: float  # d_T (m)
    target_speed: float  # v_T (m/s)
    lat_duration: float  # T_lat (s)
    lon_duration: float  # T_lon (s)
    n_candidates: int
    n_feasible: int  # kinematically feasible and inside the lane
    n_free: int  # ... and collision-free
    track_length: float | None = None

    def _s_key(self, s_query: ArrayLike) -> tuple[FloatArray, FloatArray]:
        if self.track_length is None:
            sq = np.asarray(s_query, dtype=float)
        else:  # unwrap the query next to the plan's start
            sq = self.s[0] + signed_gap(s_query, self.s[0], self.track_length)
        # strictly increasing abscissa (a stopped plan has repeated s)
        xp = np.maximum.accumulate(self.s) + 1e-9 * np.arange(self.s.size)
        return sq, xp

    def e1_ref(self, s_query: ArrayLike) -> FloatArray:
        """Planned lateral offset (m) at arc length(s) ``s_query`` (held beyond the plan's ends)."""
        sq, xp = self._s_key(s_query)
        return np.interp(sq, xp, self.d)

    def v_ref(self, s_query: ArrayLike) -> FloatArray:
        """Planned longitudinal speed ds/dt (m/s) at arc length(s) ``s_query``."""
        sq, xp = self._s_key(s_query)
        return np.interp(sq, xp, self.s_d)

    def refs(self, s_query: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(e1_ref(s_query), v_ref(s_query))`` from one unwrapping of the query."""
        sq, xp = self._s_key(s_query)
        return np.interp(sq, xp, self.d), np.interp(sq, xp, self.s_d)

    def at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(s, e1, ds/dt) of the plan interpolated at time(s) t after its start (s), e.g. on the
        MPC's own step grid; held constant beyond the horizon."""
        return (np.interp(t, self.t, self.s), np.interp(t, self.t, self.d),
                np.interp(t, self.t, self.s_d))

    @property
    def se(self) -> FloatArray:
        """The planned path as (K, 2) points [s, e1]."""
        return np.column_stack([self.s, self.d])


def _quintic(d0: float, v0: float, a0: float, dT: FloatArray, T: FloatArray) -> FloatArray:
    """Coefficients (n, 6), ascending powers, of quintics from (d0, v0, a0) to (dT, 0, 0) in T."""
    h = dT - d0
    c = np.zeros((h.size, 6))
    c[:, 0], c[:, 1], c[:, 2] = d0, v0, 0.5 * a0
    T2, T3x2, T4x2, T5x2 = _duration_terms(T.dtype.str, T.tobytes(), "quintic")
    c[:, 3] = (20 * h - 12 * v0 * T - 3 * a0 * T2) / T3x2
    c[:, 4] = (-30 * h + 16 * v0 * T + 3 * a0 * T2) / T4x2
    c[:, 5] = (12 * h - 6 * v0 * T - a0 * T2) / T5x2
    return c


@lru_cache(maxsize=32)
def _duration_terms(dtype: str, T: bytes, kind: str) -> tuple[FloatArray, ...]:
    """The terms of :func:`_quintic` (``T**2, 2 T**3, 2 T**4, 2 T**5``) or :func:`_quartic`
    (``3 T**2, 4 T**3``) that depend on the durations ``T`` (1-D, its ``dtype`` and bytes)
    alone, computed as there (the planner's durations are its parameters: the same every
    cycle; read-only)."""
    Ta = np.frombuffer(T, dtype=np.dtype(dtype))
    out = ((Ta**2, 2 * Ta**3, 2 * Ta**4, 2 * Ta**5) if kind == "quintic"
           else (3 * Ta**2, 4 * Ta**3))
    for arr in out:
        arr.setflags(write=False)
    return out


def _quartic(s0: float, v0: float, a0: float, vT: FloatArray, T: FloatArray) -> FloatArray:
    """Coefficients (n, 5) of quartics from (s0, v0, a0) to speed vT, acceleration 0 at T."""
    A = vT - v0 - a0 * T
    B = -a0
    c = np.zeros((vT.size, 5))
    c[:, 0], c[:, 1], c[:, 2] = s0, v0, 0.5 * a0
    T2x3, T3x4 = _duration_terms(T.dtype.str, T.tobytes(), "quartic")
    c[:, 3] = (3 * A - B * T) / T2x3
    c[:, 4] = (B * T - 2 * A) / T3x4
    return c


def _eval_held(c: FloatArray, T: FloatArray, t: FloatArray) -> tuple[FloatArray, ...]:
    """Value and 3 derivatives (each (n, K)) of polynomials ``c`` on ``t``, continued after T
    at the end velocity (zero acceleration and jerk)."""
    n_pow = c.shape[1]
    powers, live, after = _time_powers(T.tobytes(), t.tobytes(), n_pow)
    # the derivatives' factors k, k (k - 1), ... applied to c left to right as before
    (k,), (k2, k2m1), (k3, k3m1, k3m2) = _derivative_factors(n_pow)
    p = np.einsum("nkp,np->nk", powers, c)
    v = np.einsum("nkp,np->nk", powers[:, :, : n_pow - 1], c[:, 1:] * k)
    a = np.einsum("nkp,np->nk", powers[:, :, : n_pow - 2], c[:, 2:] * k2 * k2m1)
    j = np.einsum("nkp,np->nk", powers[:, :, : n_pow - 3], c[:, 3:] * k3 * k3m1 * k3m2)
    # after T: position continues at the end velocity, derivatives beyond velocity vanish
    p = p + v * after
    return p, v, a * live, j * live


@lru_cache(maxsize=8)
def _derivative_factors(n_pow: int) -> tuple[tuple[FloatArray, ...], ...]:
    """The integer factors of :func:`_eval_held`'s derivatives as float arrays (read-only):
    ``(k,)``, ``(k2, k2 - 1)``, ``(k3, k3 - 1, k3 - 2)`` with ``k = 1..n_pow-1``, ``k2 =
    2..``, ``k3 = 3..`` (the same numbers as the integer aranges: a float times an int64
    array converts the integers exactly)."""
    out = []
    for first in (1, 2, 3):
        k = np.arange(first, n_pow)
        out.append(tuple(np.asarray(k - m, dtype=float) for m in range(first)))
    for group in out:
        for arr in group:
            arr.setflags(write=False)
    return tuple(out)


@lru_cache(maxsize=32)
def _time_powers(T: bytes, t: bytes, n_pow: int) -> tuple[FloatArray, NDArray[np.bool_],
                                                           FloatArray]:
    """What :func:`_eval_held` takes from the durations ``T`` (n,) and the time grid ``t``
    (K,) alone (s, float64 bytes): the powers ``min(t, T)^p`` (n, K, n_pow), whether ``t < T``
    and ``max(t - T, 0)`` (n, K). The planner's durations and grid are its parameters, so this
    is the same every cycle (read-only arrays)."""
    Ta, ta = np.frombuffer(T, dtype=float), np.frombuffer(t, dtype=float)
    tc = np.minimum(ta[None, :], Ta[:, None])
    out = (tc[:, :, None] ** np.arange(n_pow), ta[None, :] < Ta[:, None],
           np.maximum(ta[None, :] - Ta[:, None], 0.0))
    for arr in out:
        arr.setflags(write=False)
    return out


class FrenetPlanner:
    """Werling-style sampling planner on a reference line; see the module docstring.

    ``road`` gives the reference curvature and lane widths (a Track works), ``v_ref`` the
    reference speed profile (m/s, constant or a function of s), ``track_length`` (m) makes s
    periodic on closed tracks, ``predictor`` forecasts opponents (default constant velocity),
    ``warm_up`` compiles (or loads from numba's cache) the candidate kernel now rather than in
    the first :meth:`plan` (seconds of import and cache load: worth it where a cycle's
    wall-clock time is its computation delay, wasted on a car that never meets an opponent)."""

    def __init__(
        self,
        road: Road,
        v_ref: float | Callable[[FloatArray], FloatArray],
        params: FrenetPlannerParams | None = None,
        *,
        track_length: float | None = None,
        predictor: Predictor | None = None,
        warm_up: bool = True,
    ) -> None:
        self.road = road
        self.params = params or FrenetPlannerParams()
        self.track_length = track_length
        self.predictor = predictor
        self._v_ref = v_ref
        p = self.params
        self.t = np.arange(round(p.horizon / p.dt) + 1) * p.dt
        # a Track's spline and width tables: the candidates' reference curvature and lane
        # widths in compiled loops (Track.curvature's / Track.widths' arithmetic; None: the
        # road's own methods)
        self._road_tables: tuple[Any, ...] | None = None
        if all(hasattr(road, a) for a in ("curvature_tables", "width_tables", "closed")):
            dseg, h = road.curvature_tables()
            self._road_tables = (
                (np.ascontiguousarray(dseg, dtype=float), float(h),
                 float(road.length) if road.closed else -1.0),
                (bool(road.closed), float(road.length),
                 *(np.ascontiguousarray(a, dtype=float) for a in road.width_tables())))
        if warm_up:
            _warm_up_candidates()

    def reference_speed(self, s: ArrayLike) -> FloatArray:
        """Reference speed (m/s) at arc length(s) s."""
        s = wrap_s(s, self.track_length)
        if callable(self._v_ref):
            return np.asarray(self._v_ref(s), dtype=float)
        return np.full(np.shape(s), float(self._v_ref))

    def predict(self, opponents: Sequence[OpponentLike]) -> Prediction:
        """Opponents predicted on the planner's time grid."""
        if self.predictor is not None:
            return self.predictor.predict(opponents, self.t, track_length=self.track_length)
        return predict_constant_velocity(opponents, self.t, track_length=self.track_length)

    def _road_at(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The road's curvature (1/m) and lane widths (left, right; m) at the candidates'
        ``s`` (n, K; m, wrapped here)."""
        kernels = None if self._road_tables is None else compiled_road()
        if kernels is None:
            kap = np.asarray(self.road.curvature(wrap_s(s, self.track_length)), float)
            return (kap, *self._lane(s))
        (dseg, h, period), widths = self._road_tables
        s = np.ascontiguousarray(s, dtype=float)
        kap, wl, wr = np.empty(s.shape), np.empty(s.shape), np.empty(s.shape)
        L = -1.0 if self.track_length is None else float(self.track_length)
        kernels[0](s, L, dseg, h, period, kap)
        kernels[1](s, L, *widths, wl, wr)
        return kap, wl, wr

    def _lane(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        return lane_widths(self.road, wrap_s(s, self.track_length))

    def _lane_at(self, s: float) -> tuple[float, float]:
        """The lane widths (left, right; m) at one ``s`` (m): :meth:`_lane`'s numbers, by
        the compiled width kernel where the road is a Track (the same bits: tested)."""
        kernels = None if self._road_tables is None else compiled_road()
        if kernels is None:
            wl, wr = self._lane(np.array([s]))
            return float(wl[0]), float(wr[0])
        wl, wr = np.empty((1, 1)), np.empty((1, 1))
        L = -1.0 if self.track_length is None else float(self.track_length)
        kernels[1](np.full((1, 1), s, dtype=float), L, *self._road_tables[1], wl, wr)
        return float(wl[0, 0]), float(wr[0, 0])

    def _lateral_targets(self, lo: float, hi: float) -> tuple[FloatArray, FloatArray]:
        """The lateral candidates' end offsets ``dT`` and durations ``TT``: a meshgrid "ij"
        of the offsets across ``[lo, hi]`` (plus ``d_ref``) and ``lat_durations``."""
        p = self.params
        n = p.n_offsets if hi > lo else 1
        offsets = np.empty(n + 1)
        if hi > lo:
            offsets[:n] = _linspace(lo, hi, n)
        else:
            offsets[0] = 0.5 * (lo + hi)
        offsets[n] = _clip(p.d_ref, min(lo, hi), max(lo, hi))
        return _grid(_unique(offsets), _floats(p.lat_durations))

    def plan(
        self,
        state: FrenetState,
        opponents: Sequence[OpponentLike] = (),
        *,
        prediction: Prediction | None = None,
    ) -> FrenetPlan:
        """Best feasible, collision-free candidate from ``state`` (or the braking plan).

        Pass ``prediction`` (on ``self.t``) to use an external forecast instead of predicting
        ``opponents`` here."""
        p = self.params
        if not all(map(math.isfinite, (state.s, state.s_d, state.s_dd, state.d, state.d_d,
                                       state.d_dd))):
            raise ConfigError("planner start state contains a non-finite value")
        pred = self.predict(opponents) if prediction is None else prediction
        if pred.s.shape[1] != self.t.size:
            raise ConfigError("prediction time grid does not match the planner's grid")
        t, dt = self.t, p.dt
        half_w = 0.5 * p.ego_width + p.lane_margin

        # lateral candidates
        wl0, wr0 = self._lane_at(state.s)
        lo, hi = -wr0 + half_w, wl0 - half_w
        dT, TT = self._lateral_targets(lo, hi)
        d, dd, ddd, dj = _eval_held(_quintic(state.d, state.d_d, state.d_dd, dT, TT), TT, t)
        # longitudinal candidates
        v_des = float(self.reference_speed(np.array([state.s]))[0])
        factors = _floats(p.speed_factors)
        speeds = np.empty(factors.size + 1)
        np.multiply(factors, v_des, out=speeds[:-1])
        speeds[-1] = max(state.s_d, 0.0)
        vT, TS = _grid(_unique(speeds), _floats(p.lon_durations))
        s, sd, sdd, sj = _eval_held(_quartic(state.s, state.s_d, state.s_dd, vT, TS), TS, t)

        # separable costs
        v_road = self.reference_speed(s)
        n_lat, n_lon = d.shape[0], s.shape[0]
        costs = _compiled_costs()
        if costs is not None and v_road.shape == s.shape and t.size <= _PAIRWISE_MAX:
            c_lat, c_lon = np.empty(n_lat), np.empty(n_lon)
            lon_ok = np.empty(n_lon, dtype=bool)
            w = np.array([p.k_j, p.k_a, p.k_v, p.k_d, dt, p.k_lat, p.k_lon, p.a_lon_max,
                          p.d_ref], dtype=float)
            f = np.ascontiguousarray
            costs(f(d), f(dd), f(ddd), f(dj), f(sd), f(sdd), f(sj),
                  f(v_road, dtype=float), w, c_lat, c_lon, lon_ok)
        else:
            c_lat = p.k_j * (dj**2).sum(1) + p.k_a * (ddd**2).sum(1) + p.k_v * (dd**2).sum(1)
            c_lat = (c_lat + p.k_d * ((d - p.d_ref) ** 2).sum(1)) * dt
            c_lon = p.k_j * (sj**2).sum(1) + p.k_a * (sdd**2).sum(1)
            c_lon = (c_lon + p.k_v * ((sd - v_road) ** 2).sum(1)) * dt
            lon_ok = (np.abs(sdd) <= p.a_lon_max).all(1) & (sd >= -1e-6).all(1)
            c_lat, c_lon = p.k_lat * c_lat, p.k_lon * c_lon

        # combined candidates: index (lat i, lon j)
        kap_r, wl, wr = self._road_at(s)
        kernel = _compiled_candidates()
        best = None
        if kernel is not None:
            lim = np.array([_V_MIN, p.kappa_max, p.a_lat_max, p.ego_length, p.ego_width,
                            p.lane_margin, p.margin_s, p.margin_e, p.k_obs])
            L = -1.0 if self.track_length is None else float(self.track_length)
            args = (d, dd, ddd, s, sd, sdd, kap_r, wl, wr, lon_ok, c_lat, c_lon, pred.s,
                    pred.e, pred.length, pred.width, lim)
            n_feas, n_free, i, j, c = kernel(*map(np.ascontiguousarray, args), L)
            best = None if (n_free and i < 0) else (n_feas, n_free, i, j, c)
        if best is None:
            best = self._best_candidate(d, dd, ddd, s, sd, sdd, kap_r, wl, wr, lon_ok, c_lat,
                                        c_lon, pred)
        n_feas, n_free, i, j, c = best
        if n_free == 0:
            return self._braking_plan(state, n_lat * n_lon, n_feas, lo, hi)
        return FrenetPlan(
            t=t.copy(), s=s[j], d=d[i], s_d=sd[j], d_d=dd[i], s_dd=sdd[j], d_dd=ddd[i],
            cost=float(c), no_free_candidate=False, reason="ok",
            target_offset=float(dT[i]), target_speed=float(vT[j]),
            lat_duration=float(TT[i]), lon_duration=float(TS[j]),
            n_candidates=n_lat * n_lon, n_feasible=n_feas, n_free=n_free,
            track_length=self.track_length,
        )

    def _best_candidate(self, d: FloatArray, dd: FloatArray, ddd: FloatArray, s: FloatArray,
                        sd: FloatArray, sdd: FloatArray, kap_r: FloatArray, wl: FloatArray,
                        wr: FloatArray, lon_ok: NDArray[np.bool_], c_lat: FloatArray,
                        c_lon: FloatArray, pred: Prediction
                        ) -> tuple[int, int, int, int, float]:
        """``(n_feasible, n_free, i, j, cost)`` of the cheapest feasible collision-free pair
        (lateral ``i``, longitudinal ``j``), arrays over all pairs (n_lat, n_lon, K): the
        numpy path of :func:`dartmpc.planning.kernels.best_candidate`."""
        p = self.params
        n_lat, n_lon = d.shape[0], s.shape[0]
        kap_r = kap_r[None]
        D, DD, DDD = d[:, None], dd[:, None], ddd[:, None]
        SD, SDD = sd[None], sdd[None]
        q = 1.0 - kap_r * D
        v_safe = np.maximum(SD, _V_MIN)
        d1 = DD / v_safe  # dd/ds
        d2 = (DDD - d1 * SDD) / v_safe**2  # d²d/ds²
        tan_t = d1 / q
        cos_t = 1.0 / np.sqrt(1.0 + tan_t**2)
        kappa = ((d2 + kap_r * d1 * tan_t) * cos_t / q + kap_r) * cos_t / q
        speed2 = (SD * q) ** 2 + DD**2
        checked = SD >= _V_MIN
        kin_ok = (
            (q > 0).all(2)
            & ((np.abs(kappa) <= p.kappa_max) | ~checked).all(2)
            & (speed2 * np.abs(kappa) <= p.a_lat_max).all(2)
        )
        sin_t = np.abs(tan_t) * cos_t
        hs = 0.5 * (p.ego_length * cos_t + p.ego_width * sin_t)  # footprint half extents
        he = 0.5 * (p.ego_length * sin_t + p.ego_width * cos_t)
        in_lane = ((D + he <= wl[None] - p.lane_margin) & (D - he >= -wr[None] + p.lane_margin))
        in_lane = in_lane[:, :, 1:].all(2)  # the start point is where it is
        feasible = kin_ok & in_lane & lon_ok[None, :]

        free = np.ones((n_lat, n_lon), bool)
        c_obs = np.zeros((n_lat, n_lon))
        if pred.n:
            ds = signed_gap(s[None, None, :, :], pred.s[:, None, None, :], self.track_length)
            de = D[None] - pred.e[:, None, None, :]  # (n_opp, n_lat, n_lon, K)
            hit_s = np.abs(ds) < hs[None] + 0.5 * pred.length[:, None, None, None] + p.margin_s
            hit_e = np.abs(de) < he[None] + 0.5 * pred.width[:, None, None, None] + p.margin_e
            free = ~(hit_s & hit_e).any(axis=(0, 3))
            dist = np.sqrt((ds * ds + de * de).min(0))  # to the nearest opponent per step
            c_obs = (1.0 / np.maximum(dist, 1e-3)).sum(2)
        cost = c_lat[:, None] + c_lon[None, :] + p.k_obs * c_obs
        valid = feasible & free
        n_feas, n_free = int(feasible.sum()), int(valid.sum())
        if n_free == 0:
            return n_feas, 0, -1, -1, float("inf")
        i, j = np.unravel_index(np.argmin(np.where(valid, cost, np.inf)), cost.shape)
        return n_feas, n_free, int(i), int(j), float(cost[i, j])

    def _braking_plan(
        self, state: FrenetState, n_cand: int, n_feas: int, lo: float, hi: float
    ) -> FrenetPlan:
        """Constant deceleration ``brake_decel`` to standstill; laterally a quintic to the
        current offset clipped into the lane, over the shortest lateral duration."""
        p, t = self.params, self.t
        v0 = max(state.s_d, 0.0)
        t_stop = v0 / p.brake_decel
        tc = np.minimum(t, t_stop)
        s = state.s + v0 * tc - 0.5 * p.brake_decel * tc**2
        sd = np.maximum(v0 - p.brake_decel * t, 0.0)
        sdd = np.where(t < t_stop, -p.brake_decel, 0.0)
        dT = np.array([np.clip(state.d, min(lo, hi), max(lo, hi))])
        T = np.array([min(p.lat_durations)])
        d, dd, ddd, _ = _eval_held(_quintic(state.d, state.d_d, state.d_dd, dT, T), T, t)
        return FrenetPlan(
            t=t.copy(), s=s, d=d[0], s_d=sd, d_d=dd[0], s_dd=sdd, d_dd=ddd[0],
            cost=float("inf"), no_free_candidate=True,
            reason="collision" if n_feas else "infeasible",
            target_offset=float(dT[0]), target_speed=0.0,
            lat_duration=float(T[0]), lon_duration=float(t_stop),
            n_candidates=n_cand, n_feasible=n_feas, n_free=0, track_length=self.track_length,
        )
