"""Estimator health: status, rejected samples, prior fallback, a 30 000-cycle soak."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dartmpc.delay import DEFAULT_ESTIMATOR, METHODS, PAPER_MODEL, make_estimator
from dartmpc.delay.health import MonitoredEstimator, Status, monitored


@pytest.mark.parametrize("method", METHODS)
def test_every_estimator_has_a_status_and_rejects_non_times(method):
    est = monitored(make_estimator(method), prior=0.1, warmup=3)
    expect = Status.VALID if method == "fixed" else Status.WARMING_UP
    assert est.status is expect
    for t in (math.nan, -0.01, math.inf, 1e6, "x"):
        assert math.isfinite(est.update(t))
    assert est.counters["accepted"] == 0
    assert (est.counters["rejected_non_finite"], est.counters["rejected_negative"],
            est.counters["rejected_absurd"]) == (3, 1, 1)
    for t in (0.05, 0.06, 0.07):
        b = est.update(t)
        assert math.isfinite(b) and b >= 0.0
    assert est.status is Status.VALID and est.counters["accepted"] == 3
    assert est.bound == pytest.approx(est.inner.bound)


def test_warming_up_uses_at_least_the_prior():
    est = monitored(make_estimator("last"), prior=0.1, warmup=2)
    assert est.update(0.02) == pytest.approx(0.1)       # warming up: max(0.02, prior)
    assert est.update(0.03) == pytest.approx(0.03)      # valid: the estimator's own


class _Exploding:
    name = "exploding"

    def __init__(self) -> None:
        self.bound, self.resets = 0.1, 0

    def update(self, t_c: float) -> float:
        self.bound = math.nan if t_c > 0.5 else t_c
        return self.bound

    def reset(self) -> None:
        self.resets += 1
        self.bound = 0.1


def test_an_invalid_bound_falls_back_to_the_prior_and_rewarms():
    inner = _Exploding()
    est = MonitoredEstimator(inner, prior=0.2, warmup=1)
    est.update(0.05)
    assert est.status is Status.VALID
    assert est.update(0.9) == 0.2 and est.status is Status.INVALID
    assert est.counters["invalid_bounds"] == 1 and inner.resets == 2  # reset() + invalid
    est.update(0.05)
    assert est.status is Status.VALID and est.bound == pytest.approx(0.05)


def test_soak_of_30000_cycles_ends_finite_with_the_target_coverage():
    """The default estimator over 30 000 samples of the paper's delay model, with 1 % of
    garbage (NaN, negative, 1e6 s) mixed in: finite bounds throughout, coverage of the
    real samples >= 0.95 (the coverage target of the runs' delay bound) over the run and over
    its last 5000 cycles, and within 0.5 % of ACI's long-run target 1 - alpha (0.97)."""
    rng = np.random.default_rng(0)
    times = PAPER_MODEL.simulate(30_000, rng)
    garbage = rng.random(30_000) < 0.01
    est = monitored(DEFAULT_ESTIMATOR.build())
    alpha = dict(DEFAULT_ESTIMATOR.params)["alpha"]
    target = 0.95
    hits, bounds = [], []
    for k, t in enumerate(times.tolist()):
        b = est.bound
        if garbage[k]:
            est.update([math.nan, -1.0, 1e6][k % 3])
            continue
        hits.append(t <= b)
        bounds.append(b)
        est.update(t)
    assert len(hits) > 29_000 and np.all(np.isfinite(bounds))
    assert est.status is Status.VALID
    assert np.mean(hits) >= target and np.mean(hits[-5000:]) >= target
    assert np.mean(hits) >= 1 - alpha - 0.005
    rejected = sum(v for k, v in est.counters.items() if k.startswith("rejected"))
    assert 200 < rejected < 400
