"""Scoring delay-bound estimators on a measured computation-time sequence.

Alignment: the bound returned by ``update(t_k)`` (row k) is the bound in use during cycle
k + 1, so it is scored against ``t_{k+1}``; row 0 is only observed (n - 1 scored cycles).
A cycle is a **miss** when its actual computation time exceeds its bound (``t > bound``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dartmpc.delay.estimators import METHODS, make_estimator
from dartmpc.errors import ConfigError


def score_bounds(actual: np.ndarray, bounds: np.ndarray) -> dict[str, float | int]:
    """Score bounds against actual compute times (s), element-wise aligned (bound k for t k).

    Returns ``miss_rate`` (fraction with actual > bound), ``mean_overestimate_ms`` (mean of
    bound - actual over covered cycles, ms; NaN if none is covered), ``longest_miss_run``
    (most consecutive misses), ``mean_bound_ms`` and ``n`` (cycles scored).
    """
    a = np.asarray(actual, dtype=float)
    b = np.asarray(bounds, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ConfigError(f"score_bounds needs equal 1-D arrays, got {a.shape} and {b.shape}")
    if a.size == 0:
        raise ConfigError("score_bounds needs at least one cycle")
    miss = a > b
    covered = ~miss
    longest = run = 0
    for m in miss:
        run = run + 1 if m else 0
        longest = max(longest, run)
    over = float(np.mean(b[covered] - a[covered]) * 1e3) if covered.any() else float("nan")
    return {
        "miss_rate": float(np.mean(miss)),
        "mean_overestimate_ms": over,
        "longest_miss_run": int(longest),
        "mean_bound_ms": float(np.mean(b) * 1e3),
        "n": int(a.size),
    }


def run_estimator(times: np.ndarray, method: str, **params: Any) -> np.ndarray:
    """Feed ``times`` (s) to a fresh estimator; element k = bound returned after row k (s)."""
    est = make_estimator(method, **params)
    return np.fromiter((est.update(t) for t in np.asarray(times, dtype=float)), float,
                       count=len(times))


def estimator_bounds(times: np.ndarray, method: str = "all", *, beta: float | None = None,
                     params: dict[str, dict[str, Any]] | None = None) -> dict[str, np.ndarray]:
    """Bounds (s) of one method (or ``"all"`` registered methods) run over ``times`` (s).

    ``beta`` overrides the INFLUENCE confidence factor (method ``influence``; default 2).
    ``params`` maps a method name to extra keyword parameters of :func:`make_estimator`.
    Element k of each array is the bound returned after row k (it applies to row k + 1).
    """
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ConfigError("a trace needs at least 2 computation times to score a bound")
    methods = METHODS if method == "all" else (method,)
    out: dict[str, np.ndarray] = {}
    for m in methods:
        kw = dict((params or {}).get(m, {}))
        if beta is not None and m == "influence":
            kw["beta"] = beta
        out[m] = run_estimator(t, m, **kw)
    return out


def score_estimator_bounds(times: np.ndarray,
                           bounds: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Score each method's bounds (as from :func:`estimator_bounds`) on ``times`` (s)."""
    t = np.asarray(times, dtype=float)
    return {m: score_bounds(t[1:], np.asarray(b)[:-1]) for m, b in bounds.items()}


def score_trace(times: np.ndarray, method: str = "all", *, beta: float | None = None,
                params: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """Score one method (or ``"all"``) on ``times`` (s): ``{method: score_bounds(...)}``.

    Parameters as :func:`estimator_bounds`; the sequence needs at least 2 values.
    """
    return score_estimator_bounds(times, estimator_bounds(times, method, beta=beta,
                                                          params=params))
