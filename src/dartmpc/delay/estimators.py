"""Online upper-bound estimators for the computation time t_c of the next control cycle.

Every estimator follows one protocol (:class:`BoundEstimator`):
``update(t_c)`` observes the measured computation time of the cycle just finished (s) and
returns the bound for the NEXT cycle (s); ``bound`` is the bound currently in use; ``reset()``
forgets everything. Before the first measurement ``bound`` is the prior ``initial`` (s).
Each update is O(1) on plain Python floats because it runs every control cycle.

Methods (registry names of :func:`make_estimator`):

- ``influence``: INFLUENCE, the adaptive Kalman filter with unknown process model and noise
  covariances of the paper, exactly the paper's reference recursion;
  bound = forecast + beta * std.
- ``fixed``: a constant bound equal to the horizon period t_h (Su et al. 2013).
- ``last``: the last measured value plus a constant ``margin`` (s).
- ``ewma``: exponentially weighted mean + k * exponentially weighted standard deviation.
- ``window-max``: the maximum of the last ``window`` measurements.
- ``aci``: online quantile tracking (adaptive conformal inference, Gibbs & Candes 2021) of the
  residual score t_c - b on top of an INFLUENCE base b = forecast + beta * std (chosen over
  ACI on the bound itself because the base follows level changes at once, and the tracked
  margin only has to learn the base's miscalibration):
  bound = b + q with q <- max(0, q + eta * (1{t_c > bound} - alpha)). The step eta is
  ``eta`` times the first measurement (scale-free, then constant, so the long-run miss rate
  converges to alpha for any sequence whose (1 - alpha) residual quantile is >= 0). The margin
  never goes negative: the bound is never below the INFLUENCE base.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from dartmpc.errors import ConfigError

#: Prior bound (s) an adaptive estimator reports before its first measurement: the clipping
#: level of the paper's racing traces (0.1 s).
INITIAL_BOUND_S = 0.1


@runtime_checkable
class BoundEstimator(Protocol):
    """An online upper bound on the next cycle's computation time (s)."""

    name: str

    def update(self, t_c: float) -> float:
        """Observe the measured compute time ``t_c`` (s); return the bound for the NEXT cycle."""
        ...

    @property
    def bound(self) -> float:
        """The bound currently in use (s)."""
        ...

    def reset(self) -> None:
        """Forget all measurements (back to the prior)."""
        ...


def _check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    value = float(value)
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not (math.isfinite(value) and ok):
        rel = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"estimator parameter {name}={value!r} must be finite and {rel}")
    return value


class _StoredBound:
    """Estimators that keep the bound for the next cycle in ``self._bound``."""

    @property
    def bound(self) -> float:
        """Bound (s) in use for the next cycle."""
        return self._bound


class InfluenceEstimator(_StoredBound):
    """INFLUENCE (adaptIve kalmaN FiLter with Unknown process modEl and Noise CovariancE).

    Scalar state x = computation time (s), process model x+ = theta0 x + theta1 with theta
    identified online by recursive least squares (forgetting lambda = (N_t - 1)/N_t), process
    and measurement noise variances Q, R (s^2) adapted from the innovation sequence (windows
    N_q, N_r). The first measurement initialises x_hat with std 0 (bound = that measurement).
    ``bound = forecast + beta * std`` with forecast = theta0 x_hat + theta1 and std = sqrt(P).
    The paper uses beta = 2; its published traces were made with beta = 5.

    Long-run guard (``theta0_max``, ``f_max``; both ``None``: the paper's reference
    recursion): after each RLS step, theta is reset to [1, 0] (the persistence model
    x+ = x) whenever theta0 (dimensionless) leaves [0, ``theta0_max``], and the RLS matrix F
    of the regressor phi = [x_hat (s), 1] is reset to the identity whenever its trace
    f00 + f11 exceeds ``f_max`` (covariance resetting). With it the forecast's model stays
    non-explosive (P-bar = theta0^2 P + Q cannot grow geometrically) and the RLS gain stays
    bounded on runs of any length; why the reference recursion needs it and what the guard
    costs on the paper's traces: ``docs/tuning.md``, "INFLUENCE".
    """

    name = "influence"

    def __init__(self, beta: float = 2.0, n_r: int = 30, n_q: int = 30, n_t: int = 30,
                 q0: float = 1e-5, r0: float = 1e-5, initial: float = INITIAL_BOUND_S,
                 theta0_max: float | None = None, f_max: float | None = None) -> None:
        self.beta = _check_positive("beta", beta, allow_zero=True)
        for key, n in (("n_r", n_r), ("n_q", n_q), ("n_t", n_t)):
            if int(n) != n or n < 2:
                raise ConfigError(f"estimator parameter {key}={n!r} must be an integer >= 2")
        self.n_r, self.n_q, self.n_t = int(n_r), int(n_q), int(n_t)
        self.theta0_max = None if theta0_max is None else _check_positive("theta0_max",
                                                                          theta0_max)
        self.f_max = None if f_max is None else _check_positive("f_max", f_max)
        self.q0 = _check_positive("q0", q0)
        self.r0 = _check_positive("r0", r0)
        self.initial = _check_positive("initial", initial, allow_zero=True)
        self._a1 = (self.n_r - 1) / self.n_r
        self._a2 = (self.n_q - 1) / self.n_q
        self._lam = (self.n_t - 1) / self.n_t
        self.reset()

    def reset(self) -> None:
        self._started = False
        self.x = 0.0          # posterior estimate x_hat (s)
        self.P = 0.0          # posterior variance (s^2)
        self.Q, self.R = self.q0, self.r0
        self.th0, self.th1 = 1.0, 0.0
        self.f00, self.f01, self.f11 = 1.0, 0.0, 1.0   # symmetric RLS matrix F
        self.e_bar = 0.0
        self.w_bar = 0.0
        self.forecast = self.initial
        self.std = 0.0
        self._bound = self.initial

    def update(self, t_c: float) -> float:
        z = float(t_c)
        if not self._started:
            self._started = True
            self.x = z
            self.forecast = self.th0 * z + self.th1
            self.std = 0.0
            self._bound = self.forecast
            return self._bound
        a1, a2, nr, nq = self._a1, self._a2, self.n_r, self.n_q
        th0, th1 = self.th0, self.th1
        x_bar = th0 * self.x + th1
        p_bar = th0 * th0 * self.P + self.Q
        e = z - x_bar
        self.e_bar = a1 * self.e_bar + (1.0 - a1) * e
        self.R = abs(a1 * self.R + (e - self.e_bar) ** 2 / (nr - 1) - p_bar / nr)
        k = p_bar / (p_bar + self.R)
        self.x = x_bar + k * e
        p_prev = self.P
        self.P = (1.0 - k) * p_bar
        w_hat = self.x - x_bar
        self.w_bar = a2 * self.w_bar + (1.0 - a2) * w_hat
        self.Q = abs(a2 * self.Q + (1.0 - a2) * (self.P - p_prev)
                     + (w_hat - self.w_bar) ** 2 / (nq - 1))
        # RLS on theta with regressor phi = [x_hat, 1]
        lam, f00, f01, f11, x = self._lam, self.f00, self.f01, self.f11, self.x
        g0 = f00 * x + f01            # F phi
        g1 = f01 * x + f11
        den = lam + x * g0 + g1       # lambda + phi' F phi
        self.f00 = (f00 - g0 * g0 / den) / lam
        self.f01 = (f01 - g0 * g1 / den) / lam
        self.f11 = (f11 - g1 * g1 / den) / lam
        if self.f_max is not None and self.f00 + self.f11 > self.f_max:
            self.f00, self.f01, self.f11 = 1.0, 0.0, 1.0
        innov = x - x_bar
        self.th0 = th0 + (self.f00 * x + self.f01) * innov
        self.th1 = th1 + (self.f01 * x + self.f11) * innov
        if self.theta0_max is not None and not 0.0 <= self.th0 <= self.theta0_max:
            self.th0, self.th1 = 1.0, 0.0
        self.forecast = self.th0 * x + self.th1
        self.std = math.sqrt(self.P)
        self._bound = self.forecast + self.beta * self.std
        return self._bound


class FixedBound:
    """Constant bound = the horizon period ``t_h`` (s), the strategy of Su et al. 2013."""

    name = "fixed"

    def __init__(self, t_h: float = 0.2) -> None:
        self.t_h = _check_positive("t_h", t_h)

    def reset(self) -> None:
        """Nothing to forget: the bound is constant."""

    @property
    def bound(self) -> float:
        return self.t_h

    def update(self, t_c: float) -> float:
        return self.t_h


class LastValue(_StoredBound):
    """Bound = last measured computation time + ``margin`` (s)."""

    name = "last"

    def __init__(self, margin: float = 0.0, initial: float = INITIAL_BOUND_S) -> None:
        self.margin = _check_positive("margin", margin, allow_zero=True)
        self.initial = _check_positive("initial", initial, allow_zero=True)
        self.reset()

    def reset(self) -> None:
        self._bound = self.initial

    def update(self, t_c: float) -> float:
        self._bound = float(t_c) + self.margin
        return self._bound


class EwmaBound(_StoredBound):
    """Bound = EW mean + ``k`` * EW standard deviation (weight ``a`` on the newest sample).

    Incremental EW variance (Finch 2009): d = t - m; m += a d; v = (1 - a)(v + a d^2).
    The first measurement initialises m = t, v = 0.
    """

    name = "ewma"

    def __init__(self, a: float = 0.1, k: float = 3.0, initial: float = INITIAL_BOUND_S) -> None:
        a = float(a)
        if not (0.0 < a <= 1.0):
            raise ConfigError(f"estimator parameter a={a!r} must be in (0, 1]")
        self.a = a
        self.k = _check_positive("k", k, allow_zero=True)
        self.initial = _check_positive("initial", initial, allow_zero=True)
        self.reset()

    def reset(self) -> None:
        self._started = False
        self.mean = 0.0
        self.var = 0.0
        self._bound = self.initial

    def update(self, t_c: float) -> float:
        t = float(t_c)
        if not self._started:
            self._started = True
            self.mean, self.var = t, 0.0
        else:
            d = t - self.mean
            self.mean += self.a * d
            self.var = (1.0 - self.a) * (self.var + self.a * d * d)
        self._bound = self.mean + self.k * math.sqrt(self.var)
        return self._bound


class WindowMax(_StoredBound):
    """Bound = maximum of the last ``window`` measurements (monotone deque, amortised O(1))."""

    name = "window-max"

    def __init__(self, window: int = 20, initial: float = INITIAL_BOUND_S) -> None:
        if int(window) != window or window < 1:
            raise ConfigError(f"estimator parameter window={window!r} must be an integer >= 1")
        self.window = int(window)
        self.initial = _check_positive("initial", initial, allow_zero=True)
        self.reset()

    def reset(self) -> None:
        self._n = 0
        self._q: deque[tuple[int, float]] = deque()   # (index, value), values decreasing
        self._bound = self.initial

    def update(self, t_c: float) -> float:
        t = float(t_c)
        q = self._q
        while q and q[-1][1] <= t:
            q.pop()
        q.append((self._n, t))
        if q[0][0] <= self._n - self.window:
            q.popleft()
        self._n += 1
        self._bound = q[0][1]
        return self._bound


class AciBound(_StoredBound):
    """INFLUENCE bound raised by an online quantile tracker (Gibbs & Candes 2021).

    The defaults (alpha = 0.03, eta = 0.05, beta = 2: the paper's INFLUENCE bound plus a
    conformal margin; the base runs with the long-run guard theta0_max = 1.5, f_max = 1e3 of
    :class:`InfluenceEstimator`, pass ``None`` for the reference recursion) are
    :data:`DEFAULT_ESTIMATOR`.
    base b = INFLUENCE forecast + ``beta`` * std (``beta = 0``: the point forecast); bound =
    b + q, q <- max(0, q + eta (1{t_c > bound} - alpha)) with eta = ``eta`` * (first
    measurement) s, constant afterwards. Long-run miss rate -> ``alpha``.
    """

    name = "aci"

    def __init__(self, alpha: float = 0.03, eta: float = 0.05, beta: float = 2.0,
                 initial: float = INITIAL_BOUND_S, theta0_max: float | None = 1.5,
                 f_max: float | None = 1e3, **influence: Any) -> None:
        alpha = float(alpha)
        if not (0.0 < alpha < 1.0):
            raise ConfigError(f"estimator parameter alpha={alpha!r} must be in (0, 1)")
        self.alpha = alpha
        self.eta = _check_positive("eta", eta)
        self.initial = _check_positive("initial", initial, allow_zero=True)
        self._base = InfluenceEstimator(beta=beta, initial=initial, theta0_max=theta0_max,
                                        f_max=f_max, **influence)
        self.reset()

    def reset(self) -> None:
        self._base.reset()
        self.q = 0.0
        self._step = 0.0
        self._bound = self.initial

    def update(self, t_c: float) -> float:
        t = float(t_c)
        if self._step == 0.0:
            self._step = self.eta * max(t, 1e-6)
        else:
            miss = 1.0 if t > self._bound else 0.0
            self.q = max(0.0, self.q + self._step * (miss - self.alpha))
        self._bound = self._base.update(t) + self.q
        return self._bound


_REGISTRY: dict[str, type] = {
    "influence": InfluenceEstimator,
    "fixed": FixedBound,
    "last": LastValue,
    "ewma": EwmaBound,
    "window-max": WindowMax,
    "aci": AciBound,
}

#: Registry names, in reporting order.
METHODS: tuple[str, ...] = tuple(_REGISTRY)


def build_registered(registry: dict[str, type], method: str, what: str,
                     params: dict[str, Any]) -> Any:
    """``registry[method](**params)``; ConfigError naming ``what`` (e.g. "delay-bound method")
    for an unknown method (listing the known) or invalid / unknown parameters."""
    cls = registry.get(method)
    if cls is None:
        raise ConfigError(f"unknown {what} {method!r} (known: {', '.join(registry)})")
    try:
        return cls(**params)
    except TypeError as exc:
        raise ConfigError(f"bad parameters for {what} {method!r}: {exc}") from None


def make_estimator(method: str, **params: Any) -> BoundEstimator:
    """Build the estimator registered as ``method`` with keyword ``params``.

    Raises :class:`ConfigError` for an unknown method or an invalid / unknown parameter.
    """
    return build_registered(_REGISTRY, method, "delay-bound method", params)


@dataclass(frozen=True)
class EstimatorSpec:
    """A registry method name plus keyword parameters (immutable, hashable, picklable)."""

    method: str
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        """The parameters as keyword arguments of :func:`make_estimator`."""
        return dict(self.params)

    def build(self) -> BoundEstimator:
        """A new estimator ``make_estimator(method, **kwargs)``."""
        return make_estimator(self.method, **self.kwargs)


#: The estimator the controllers use unless configured otherwise: the paper's INFLUENCE bound
#: (beta = 2, with the long-run guard) raised by an ACI margin targeting a 3 % miss rate.
#: Chosen from ``dartmpc delay-bound TRACE --method all`` plus a parameter sweep on the
#: reference traces: the candidate with the smallest mean over-estimate among those missing
#: <= 4.5 % on both unclipped road traces (4.2 % on roadA, 3.6 % on times_500, vs 13.3 % /
#: 12.8 % for INFLUENCE beta = 2). Unlike a larger fixed beta, its long-run miss rate is driven
#: to alpha whatever the delay distribution, and the guard keeps it finite on long runs.
DEFAULT_ESTIMATOR = EstimatorSpec("aci", (("alpha", 0.03), ("eta", 0.05), ("beta", 2.0),
                                          ("theta0_max", 1.5), ("f_max", 1e3)))
