"""Estimator health: a status for every bound estimator and a fallback to a prior bound.

In the spirit of openpilot's ``lagd`` (an online lag estimate used only once it is valid,
the configured default before): :class:`MonitoredEstimator` wraps any
:class:`~dartmpc.delay.estimators.BoundEstimator` and

- rejects (and counts) measurements that are not a computation time: NaN, inf, negative, or
  above ``max_time`` (s); the wrapped estimator never sees them;
- reports a :class:`Status`: ``warming up`` until ``warmup`` measurements were accepted,
  ``valid`` afterwards, ``invalid`` when the wrapped bound is non-finite, negative or above
  ``max_bound`` (then the wrapped estimator is reset and warms up again);
- uses ``bound`` = the wrapped bound when valid, ``max(prior, wrapped bound)`` while warming
  up and ``prior`` when invalid, so a poisoned estimator can never hand the controller a NaN
  or absurd bound.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

from dartmpc.errors import ConfigError


class Status(str, Enum):
    """Health of a bound estimator."""

    WARMING_UP = "warming up"
    VALID = "valid"
    INVALID = "invalid"


#: Largest computation time (s) accepted as a measurement.
MAX_TIME_S = 10.0


class MonitoredEstimator:
    """A bound estimator with a status, rejected-sample counters and a prior fallback.

    Args:
        inner: the wrapped estimator (``update``, ``bound``, ``reset``).
        prior: bound (s) used while warming up (at least) and while invalid.
        warmup: accepted measurements before the status is valid.
        max_time: measurements above this (s) are rejected as absurd.
        max_bound: a wrapped bound above this (s) (or non-finite, or negative) is invalid.
    """

    def __init__(self, inner: Any, *, prior: float = 0.1, warmup: int = 5,
                 max_time: float = MAX_TIME_S, max_bound: float = MAX_TIME_S) -> None:
        for key, v in (("prior", prior), ("max_time", max_time), ("max_bound", max_bound)):
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"estimator health: {key}={v!r} must be finite and >= 0")
        if int(warmup) != warmup or warmup < 0:
            raise ConfigError(f"estimator health: warmup={warmup!r} must be an integer >= 0")
        self.inner = inner
        self.name = inner.name
        self.prior, self.warmup = float(prior), int(warmup)
        self.max_time, self.max_bound = float(max_time), float(max_bound)
        self.reset()

    def reset(self) -> None:
        """Forget every measurement and counter (back to warming up on the prior)."""
        self.inner.reset()
        self._accepted = 0
        self.counters = {"accepted": 0, "rejected_non_finite": 0, "rejected_negative": 0,
                         "rejected_absurd": 0, "invalid_bounds": 0}
        self._invalid = False

    @property
    def status(self) -> Status:
        """The estimator's health now."""
        if self._invalid:
            return Status.INVALID
        return Status.VALID if self._accepted >= self.warmup else Status.WARMING_UP

    def _inner_ok(self, b: float) -> bool:
        return math.isfinite(b) and 0.0 <= b <= self.max_bound

    @property
    def bound(self) -> float:
        """The bound (s) in use for the next cycle (see the module docstring)."""
        b = float(self.inner.bound)
        if self._invalid or not self._inner_ok(b):
            return self.prior
        return b if self._accepted >= self.warmup else max(b, self.prior)

    def update(self, t_c: float) -> float:
        """Observe ``t_c`` (s; rejected and counted unless a plausible time); return the bound."""
        try:
            t = float(t_c)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            self.counters["rejected_non_finite"] += 1
        elif t < 0.0:
            self.counters["rejected_negative"] += 1
        elif t > self.max_time:
            self.counters["rejected_absurd"] += 1
        else:
            self.counters["accepted"] += 1
            self._accepted += 1
            self._invalid = False
            if not self._inner_ok(float(self.inner.update(t))):
                self.counters["invalid_bounds"] += 1
                self._invalid = True
                self.inner.reset()
                self._accepted = 0
        return self.bound

    def health(self) -> dict[str, Any]:
        """Status, bound and counters (for result.json)."""
        return {"status": self.status.value, "bound_s": self.bound, **self.counters}


def monitored(estimator: Any, **health: Any) -> MonitoredEstimator:
    """``estimator`` wrapped in a :class:`MonitoredEstimator` (returned as is when it already
    is one). A constant bound (``fixed``) has nothing to learn: it is valid at once."""
    if isinstance(estimator, MonitoredEstimator):
        return estimator
    if getattr(estimator, "name", "") == "fixed":
        health["warmup"] = 0
    return MonitoredEstimator(estimator, **health)
