"""Online estimators of the actuation delay t_a and the steering lag K_delta, with a bound.

The steering actuator of the plant (DESIGN.md, "Time model"): a command issued at tau acts at
tau + t_a, and the steering angle then follows delta_a' = K_delta (delta - delta_a) (rate
limited). An estimator sees, once per low-level tick (period h, s), what the controller side
knows: the command it issued (rad), the measured steering angle (rad; NaN where it is not
measured), the measured yaw rate (rad/s) and speed (m/s).

Protocol (``ActuationEstimator``): ``update(t, delta_cmd, delta_meas, yaw_rate, vx)`` feeds
one tick; ``estimate`` is the :class:`ActuationEstimate` in use; ``reset()`` forgets
everything. ``estimate.status`` is ``warming-up`` (window not yet full), ``valid`` (the
current window identifies both parameters) or ``invalid`` (not excited, or the fit is not
identifiable / leaves the prior range). The values in use (``t_a``, ``t_a_bound``,
``K_delta``, ``K_delta_low``) are the last valid ones, or the prior before the first valid
window: an invalid window never moves them.

Methods (registry names of :func:`make_actuation_estimator`):

- ``lag-fit``: first-order-lag-plus-dead-time fit over a sliding window. For each candidate
  delay d on a grid (``resolution`` s over the prior range) the equation-error least squares
  delta[k+1] - delta[k] = a (u(t_k - d) - delta[k]) (u linearly interpolated between ticks:
  a fractional delay), K_delta = -ln(1 - a) / h. Ticks where the actuator is rate limited are
  left out. The point estimate is the candidate with the least residual; the confidence set is
  every candidate whose residual sum of squares is within an F-test of the best
  (SSE_d <= SSE_min (1 + F_{1,n_eff-2}(1 - alpha) / (n_eff - 2)), with n_eff the window's
  length corrected for the residuals' lag-1 autocorrelation); ``t_a_bound`` = the set's
  largest delay + ``resolution``, ``K_delta_low`` = the smallest K_delta fitted in the set.
  Without steering measurement (``signal: yaw``) the same fit runs on the kinematic steering
  angle atan(wheelbase r / v_x) (a proxy that adds the yaw response's lag to the estimate: the
  bound errs on the long side).
- ``xcorr``: openpilot-``lagd``-style: the lag of the peak cross-correlation between the
  increments of the delayed command and of the measured angle over the window is the delay
  estimate (biased toward longer delays when the command is smooth and the lag slow: the
  lag's response smears the peak to its far side); bound = the largest lag whose correlation
  is above ``peak_share`` of the peak, + ``resolution``; K_delta from the least squares at
  the peak's lag.
- ``prior``: never estimates; reports the prior (the "assumed" controller as an estimator).

All times are in seconds, angles in rad, K_delta in 1/s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.stats import f as f_dist

from dartmpc.delay.estimators import build_registered
from dartmpc.errors import ConfigError

STATUSES: tuple[str, ...] = ("warming-up", "valid", "invalid")

#: Default prior: the paper's offline actuation delay (s) and range the estimate must lie in.
PRIOR_T_A_S = 0.03
T_A_RANGE_S = (0.0, 0.3)
#: Default prior steering bandwidth (1/s; the race car's identified value) and its range.
PRIOR_K_DELTA = 11.0
K_DELTA_RANGE = (2.0, 60.0)


@dataclass(frozen=True)
class ActuationEstimate:
    """What an estimator reports (s, 1/s). ``t_a``/``K_delta``: point estimates in use;
    ``t_a_bound``: upper confidence bound on t_a; ``K_delta_low``: lower confidence bound on
    K_delta (the slowest actuator the data allow); ``status``: of the latest window;
    ``n``: ticks in that window; ``fresh``: the values come from the latest window."""

    status: str
    t_a: float
    t_a_bound: float
    K_delta: float
    K_delta_low: float
    n: int = 0
    fresh: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {"status": self.status, "t_a_s": self.t_a, "t_a_bound_s": self.t_a_bound,
                "K_delta_1ps": self.K_delta, "K_delta_low_1ps": self.K_delta_low,
                "n": self.n, "fresh": self.fresh}


@runtime_checkable
class ActuationEstimator(Protocol):
    """An online estimate of (t_a, K_delta) with an upper bound on t_a."""

    name: str

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float) -> None:
        """Feed one low-level tick at ``t`` (s): issued command, measured angle (NaN: none),
        yaw rate (rad/s), speed (m/s)."""
        ...

    @property
    def estimate(self) -> ActuationEstimate:
        """The estimate in use (last valid values, or the prior)."""
        ...

    def reset(self) -> None:
        """Forget all samples (back to the prior)."""
        ...


def _range(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"actuation estimator: {name} must be two numbers [lo, hi]") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ConfigError(f"actuation estimator: {name} must satisfy 0 <= lo < hi, got {value!r}")
    return lo, hi


def _positive(name: str, value: Any, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"actuation estimator: {name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ConfigError(f"actuation estimator: {name} must be {'>= 0' if zero_ok else '> 0'}, "
                          f"got {value!r}")
    return v


class PriorOnly:
    """Never estimates: the prior (``t_a`` s, ``K_delta`` 1/s) with status ``invalid``."""

    name = "prior"

    def __init__(self, prior_t_a: float = PRIOR_T_A_S, prior_K_delta: float = PRIOR_K_DELTA,
                 **_: Any) -> None:
        self._est = ActuationEstimate("invalid", _positive("prior_t_a", prior_t_a, True),
                                      _positive("prior_t_a", prior_t_a, True),
                                      _positive("prior_K_delta", prior_K_delta),
                                      _positive("prior_K_delta", prior_K_delta))

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float) -> None:
        """Ignored."""

    @property
    def estimate(self) -> ActuationEstimate:
        return self._est

    def reset(self) -> None:
        """Nothing to forget."""


class _WindowEstimator:
    """Sliding-window bookkeeping shared by the fitting estimators.

    ``tick``: sample period h (s; the log's / low-level loop's); ``window``: seconds of samples
    per fit (the first fits, from ``min_window`` s of samples on, use what there is: the
    warm-up on the prior lasts ``min_window``, not ``window``); ``refit_every``: ticks between
    fits; ``min_excitation``: minimum standard
    deviation of the command over the window (rad) — below it the window is ``invalid``;
    ``rate_max``: actuator rate limit (rad/s; ticks within 90 % of it are left out; None: no
    limit); ``signal``: ``angle`` (measured steering angle) or ``yaw`` (kinematic proxy from
    yaw rate and speed, needs ``wheelbase`` m); ``prior_*`` / ``*_range``: the prior and the
    range a valid estimate must lie in.
    """

    name = "window"

    def __init__(self, *, tick: float = 0.01, window: float = 3.0, refit_every: int = 10,
                 min_excitation: float = 0.004, rate_max: float | None = None,
                 signal: str = "angle", wheelbase: float | None = None,
                 min_speed: float = 3.0,
                 prior_t_a: float = PRIOR_T_A_S, t_a_range: Any = T_A_RANGE_S,
                 prior_K_delta: float = PRIOR_K_DELTA, K_delta_range: Any = K_DELTA_RANGE,
                 resolution: float = 0.005, min_window: float = 1.0) -> None:
        self.tick = _positive("tick", tick)
        self.window = _positive("window", window)
        if int(refit_every) != refit_every or refit_every < 1:
            raise ConfigError(f"actuation estimator: refit_every must be an integer >= 1, "
                              f"got {refit_every!r}")
        self.refit_every = int(refit_every)
        self.min_excitation = _positive("min_excitation", min_excitation, True)
        self.rate_max = None if rate_max is None else _positive("rate_max", rate_max)
        if signal not in ("angle", "yaw"):
            raise ConfigError(f"actuation estimator: signal must be angle or yaw, got {signal!r}")
        if signal == "yaw" and wheelbase is None:
            raise ConfigError("actuation estimator: signal 'yaw' needs the wheelbase (m)")
        self.signal = signal
        self.wheelbase = None if wheelbase is None else _positive("wheelbase", wheelbase)
        self.min_speed = _positive("min_speed", min_speed)
        self.t_a_range = _range("t_a_range", t_a_range)
        self.K_range = _range("K_delta_range", K_delta_range)
        self.prior_t_a = _positive("prior_t_a", prior_t_a, True)
        self.prior_K = _positive("prior_K_delta", prior_K_delta)
        self.resolution = _positive("resolution", resolution)
        self.min_window = _positive("min_window", min_window)
        lo, hi = self.t_a_range
        self.candidates = lo + self.resolution * np.arange(round((hi - lo) / self.resolution) + 1)
        self._lag_max = math.ceil(self.candidates[-1] / self.tick) + 1
        self._n = round(self.window / self.tick)
        self._n_min = min(self._n, round(self.min_window / self.tick))
        self.reset()

    def reset(self) -> None:
        cap = self._n + self._lag_max + 2
        self._u: deque[float] = deque(maxlen=cap)
        self._y: deque[float] = deque(maxlen=cap)
        self._since = 0
        self._est = ActuationEstimate("warming-up", self.prior_t_a, self.prior_t_a,
                                      self.prior_K, self.prior_K)

    @property
    def estimate(self) -> ActuationEstimate:
        return self._est

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float) -> None:
        y = float(delta_meas)
        if self.signal == "yaw":
            v = float(vx)
            y = math.atan(self.wheelbase * float(yaw_rate) / v) if v > self.min_speed else math.nan
        self._u.append(float(delta_cmd))
        self._y.append(y)
        self._since += 1
        if len(self._u) >= self._n_min + self._lag_max + 1 and self._since >= self.refit_every:
            self._since = 0
            self._refit()

    def _refit(self) -> None:
        u = np.fromiter(self._u, float)
        y = np.fromiter(self._y, float)
        fit = self.fit(u, y)
        n = min(self._n, y.size - self._lag_max - 1)
        prev = self._est
        if fit is None:
            self._est = ActuationEstimate("invalid", prev.t_a, prev.t_a_bound, prev.K_delta,
                                          prev.K_delta_low, n, False)
        else:
            self._est = ActuationEstimate("valid", *fit, n=n, fresh=True)

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        """(t_a, t_a_bound, K_delta, K_delta_low) from commands ``u`` and angles ``y`` on the
        tick grid (the last ``window`` s are fitted), or None when not identifiable."""
        raise NotImplementedError

    # --- shared pieces ---------------------------------------------------------------------
    def _regressors(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray] | None:
        """(X (M, n): u(t_k - d_i) - y_k per candidate, target y_{k+1} - y_k (n,), mask (n,))
        over the last window, or None when the command is not excited."""
        n = min(self._n, y.size - self._lag_max - 1)   # the window grows to ``window``
        if n < self._n_min:
            return None
        end = y.size - 1                      # y[k+1] needed
        k = np.arange(end - n, end)           # fitted ticks
        dy = y[k + 1] - y[k]
        ok = np.isfinite(dy)
        if self.rate_max is not None:
            ok &= np.abs(dy) < 0.9 * self.rate_max * self.tick
        if ok.sum() < max(20, n // 4) or float(np.std(u[k])) < self.min_excitation:
            return None
        q = self.candidates / self.tick
        j = np.floor(q + 1e-9).astype(int)
        f = (q - j)[:, None]
        idx = k[None, :] - j[:, None]
        ud = (1.0 - f) * u[idx] + f * u[idx - 1]
        return ud - y[k][None, :], dy, ok

    def _in_range(self, t_a: float, K: float) -> bool:
        lo, hi = self.t_a_range
        # the largest candidate is the grid's edge: the truth may lie beyond it
        return (lo <= t_a < hi - 0.5 * self.resolution
                and self.K_range[0] <= K <= self.K_range[1])

    def _gain_to_K(self, a: np.ndarray) -> np.ndarray:
        a = np.clip(a, 1e-9, 1.0 - 1e-9)
        return -np.log1p(-a) / self.tick


@lru_cache(maxsize=1024)
def _f_quantile(q: float, dof: int) -> float:
    """Quantile ``q`` of the F(1, dof) distribution."""
    return float(f_dist.ppf(q, 1, dof))


class LagFit(_WindowEstimator):
    """First-order lag plus dead time, least squares per candidate delay, F-test bound (see
    the module docstring). ``alpha``: the F-test's level (0.01: a 99 % confidence set);
    ``min_contrast``: the best residual must be at most this share of the median candidate's
    (a flat residual profile does not identify the delay → ``invalid``); ``short_window``
    (s): the newest part of the window is fitted on its own as well — when its confidence
    set excludes the whole window's estimate the delay has changed and the short fit is
    used; otherwise the bound is the larger of the two (None: no short fit)."""

    name = "lag-fit"

    def __init__(self, alpha: float = 0.01, min_contrast: float = 0.5,
                 short_window: float | None = 1.0, **kw: Any) -> None:
        alpha = float(alpha)
        if not 0.0 < alpha < 1.0:
            raise ConfigError(f"actuation estimator: alpha must be in (0, 1), got {alpha!r}")
        self.alpha = alpha
        self.min_contrast = _positive("min_contrast", min_contrast)
        self.short_window = None if short_window is None else _positive("short_window",
                                                                         short_window)
        super().__init__(**kw)
        if self.short_window is not None and self.short_window >= self.window:
            raise ConfigError("actuation estimator: short_window must be shorter than window")

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        reg = self._regressors(u, y)
        if reg is None:
            return None
        X, dy, ok = reg
        whole = self._profile(X[:, ok], dy[ok])
        if self.short_window is None:
            return None if whole is None else whole[:4]
        m = round(self.short_window / self.tick)
        tail = np.zeros(ok.shape, dtype=bool)
        tail[-m:] = True
        sel = ok & tail
        short = None
        if sel.sum() >= m // 2 and float(np.std(u[-m - 1:-1])) >= self.min_excitation:
            short = self._profile(X[:, sel], dy[sel])
        if short is None:
            return None if whole is None else whole[:4]
        if whole is None:
            return short[:4]
        lo_i, hi_i = short[4]
        best_whole = round((whole[0] - self.t_a_range[0]) / self.resolution)
        if not lo_i <= best_whole <= hi_i:
            return short[:4]   # the delay changed within the window: the newest data decide
        return whole[0], max(whole[1], short[1]), whole[2], min(whole[3], short[3])

    def _profile(self, X: np.ndarray, dy: np.ndarray) -> tuple | None:
        """(t_a, bound, K, K_low, (lo, hi) confidence-set indices) of one least-squares
        profile over the candidates, or None when it does not identify the delay."""
        sxx = np.einsum("ij,ij->i", X, X)
        sxy = X @ dy
        if dy.size < 10 or not np.all(sxx > 0):
            return None
        a = sxy / sxx
        sse = np.maximum(float(dy @ dy) - sxy * a, 0.0)
        best = int(np.argmin(sse))
        sse_min = float(sse[best])
        if not sse_min <= self.min_contrast * float(np.median(sse)):
            return None
        K = self._gain_to_K(a)
        t_best, K_best = float(self.candidates[best]), float(K[best])
        if not (0.0 < a[best] < 1.0 and self._in_range(t_best, K_best)):
            return None
        r = dy - a[best] * X[best]
        n = r.size
        rho = float(np.dot(r[1:], r[:-1]) / max(float(r @ r), 1e-300))
        rho = min(max(rho, 0.0), 0.99)
        n_eff = max(n * (1.0 - rho) / (1.0 + rho), 5.0)
        dof = int(n_eff) - 2
        thresh = sse_min * (1.0 + _f_quantile(1.0 - self.alpha, dof) / dof) + 1e-18
        # the confidence set: the contiguous run of candidates around the best within thresh
        lo_i = hi_i = best
        while lo_i > 0 and sse[lo_i - 1] <= thresh:
            lo_i -= 1
        while hi_i + 1 < sse.size and sse[hi_i + 1] <= thresh:
            hi_i += 1
        if hi_i == sse.size - 1:
            return None   # the bound is the grid's edge: the data do not bound the delay
        bound = float(self.candidates[hi_i]) + self.resolution
        K_set = K[lo_i:hi_i + 1]
        K_low = float(np.min(K_set[np.isfinite(K_set)]))
        return t_best, bound, K_best, min(K_low, K_best), (lo_i, hi_i)


class CrossCorrelation(_WindowEstimator):
    """openpilot-``lagd``-style: the lag of the peak cross-correlation between the increments
    of the command and of the measured angle; ``peak_share``: the share of the peak whose lag
    range sets the bound."""

    name = "xcorr"

    def __init__(self, peak_share: float = 0.95, **kw: Any) -> None:
        share = float(peak_share)
        if not 0.0 < share < 1.0:
            raise ConfigError(f"actuation estimator: peak_share must be in (0, 1), got {share!r}")
        self.peak_share = share
        super().__init__(**kw)

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        reg = self._regressors(u, y)
        if reg is None:
            return None
        X, dy, ok = reg
        ud = X + (y[-X.shape[1] - 1:-1])[None, :]   # the delayed command u(t_k - d_i)
        du = np.diff(ud, axis=1)
        both = ok[1:] & ok[:-1]
        corr = du[:, both] @ dy[1:][both]
        best = int(np.argmax(corr))
        if not corr[best] > 0:
            return None
        sxx = np.einsum("ij,ij->i", X[:, ok], X[:, ok])
        a = np.einsum("ij,j->i", X[:, ok], dy[ok]) / np.maximum(sxx, 1e-300)
        K = self._gain_to_K(a)
        t_best, K_best = float(self.candidates[best]), float(K[best])
        if not (0.0 < a[best] < 1.0 and self._in_range(t_best, K_best)):
            return None
        # the lag range around the peak above peak_share of it
        lo_i = hi_i = best
        while lo_i > 0 and corr[lo_i - 1] >= self.peak_share * corr[best]:
            lo_i -= 1
        while hi_i + 1 < len(corr) and corr[hi_i + 1] >= self.peak_share * corr[best]:
            hi_i += 1
        if hi_i == len(self.candidates) - 1:
            return None
        bound = float(self.candidates[hi_i]) + self.resolution
        return t_best, bound, K_best, min(float(np.min(K[lo_i:hi_i + 1])), K_best)


_REGISTRY: dict[str, type] = {"lag-fit": LagFit, "xcorr": CrossCorrelation, "prior": PriorOnly}

#: Registry names, in reporting order.
METHODS: tuple[str, ...] = tuple(_REGISTRY)

#: The estimator the controllers use with ``auto`` unless configured otherwise.
DEFAULT_METHOD = "lag-fit"


def make_actuation_estimator(method: str = DEFAULT_METHOD, **params: Any) -> ActuationEstimator:
    """Build the estimator registered as ``method`` with keyword ``params``.

    Raises :class:`ConfigError` for an unknown method or an invalid / unknown parameter.
    """
    return build_registered(_REGISTRY, method, "actuation estimator", params)
