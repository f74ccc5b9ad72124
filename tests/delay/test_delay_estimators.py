"""Delay-bound estimators: golden INFLUENCE vectors, behaviour on constructed sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.delay import (
    DEFAULT_ESTIMATOR,
    METHODS,
    BoundEstimator,
    load_trace,
    make_estimator,
    run_estimator,
    score_trace,
)
from dartmpc.errors import ConfigError

ADAPTIVE = [m for m in METHODS if m != "fixed"]


def test_influence_reproduces_published_racing_traces(shared_data):
    files = sorted((shared_data / "reference-traces").glob("racing*.csv"))
    assert len(files) == 10
    for f in files:
        data = np.loadtxt(f)
        est = make_estimator("influence", beta=5)
        forecasts, bounds = [], []
        for z in data[:, 1]:
            bounds.append(est.update(z))
            forecasts.append(est.forecast)
        np.testing.assert_allclose(forecasts, data[:, 0], rtol=0, atol=1e-12, err_msg=f.name)
        np.testing.assert_allclose(bounds, data[:, 2], rtol=0, atol=1e-12, err_msg=f.name)


def test_influence_first_call_returns_measurement_with_zero_std():
    est = make_estimator("influence")
    assert est.update(0.042) == 0.042
    assert est.std == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_protocol_and_reset(method):
    est = make_estimator(method)
    assert isinstance(est, BoundEstimator)
    assert est.name == method
    prior = est.bound
    seq = np.random.default_rng(1).uniform(0.03, 0.08, 50)
    first = [est.update(t) for t in seq]
    assert est.bound == first[-1]
    est.reset()
    assert est.bound == prior
    assert [est.update(t) for t in seq] == first


@pytest.mark.parametrize("method", ADAPTIVE)
@given(c=st.floats(1e-4, 1.0))
@settings(max_examples=25, deadline=None)
def test_constant_input_is_covered(method, c):
    est = make_estimator(method)
    bounds = [est.update(c) for _ in range(200)]
    assert all(b >= c for b in bounds[1:])
    assert all(math.isfinite(b) for b in bounds)


def test_fixed_is_the_horizon_period():
    est = make_estimator("fixed", t_h=0.3)
    assert est.bound == 0.3
    assert est.update(0.5) == 0.3


@pytest.mark.parametrize("method", ADAPTIVE)
def test_step_change_is_tracked(method):
    rng = np.random.default_rng(3)
    seq = np.concatenate([0.040 + 0.002 * rng.standard_normal(150),
                          0.080 + 0.002 * rng.standard_normal(150)])
    bounds = run_estimator(seq, method)
    # 50 cycles after the step every method sits at the new level, not absurdly loosely ...
    late = bounds[200:-1]
    assert 0.076 < np.median(late) < 0.080 + 0.03, method
    assert np.median(bounds[100:149]) < 0.070, method   # ... and before it, at the old one
    if method != "last":   # the last value misses half of i.i.d. noise by construction
        assert np.mean(seq[201:] > late) < 0.2, method


def test_aci_long_run_miss_rate_is_alpha_on_iid():
    rng = np.random.default_rng(7)
    seq = np.abs(0.05 + 0.01 * rng.standard_normal(20_000))
    for alpha in (0.03, 0.1):
        r = score_trace(seq, "aci", params={"aci": {"alpha": alpha}})["aci"]
        assert abs(r["miss_rate"] - alpha) < 0.2 * alpha, (alpha, r)


def test_aci_is_never_below_its_influence_base():
    seq = np.random.default_rng(2).gamma(4.0, 0.01, 500)
    base = run_estimator(seq, "influence", beta=2.0, theta0_max=1.5, f_max=1e3)
    aci = run_estimator(seq, "aci", beta=2.0, theta0_max=1.5, f_max=1e3)
    assert np.all(aci >= base - 1e-15)


def test_reference_influence_diverges_on_long_runs_and_the_guard_fixes_it():
    seq = np.abs(0.05 + 0.01 * np.random.default_rng(7).standard_normal(15_000))
    assert not np.all(np.isfinite(run_estimator(seq, "influence")))
    guarded = run_estimator(seq, "influence", theta0_max=1.5, f_max=1e3)
    assert np.all(np.isfinite(guarded)) and guarded.max() < 1.0
    default = run_estimator(seq, DEFAULT_ESTIMATOR.method, **DEFAULT_ESTIMATOR.kwargs)
    late_miss = np.mean(seq[7501:] > default[7500:-1])
    assert np.all(np.isfinite(default)) and abs(late_miss - 0.03) < 0.01


def test_guard_is_inactive_on_the_reference_traces(shared_data):
    for f in sorted((shared_data / "reference-traces").glob("racing*.csv")):
        t = load_trace(f)
        np.testing.assert_array_equal(run_estimator(t, "influence", beta=5),
                                      run_estimator(t, "influence", beta=5, theta0_max=2.0,
                                                    f_max=1e3))


def test_window_max_is_the_max_of_the_window():
    seq = np.random.default_rng(5).uniform(0, 1, 300)
    bounds = run_estimator(seq, "window-max", window=7)
    expect = [seq[max(0, k - 6):k + 1].max() for k in range(seq.size)]
    np.testing.assert_array_equal(bounds, expect)


def test_ewma_matches_closed_form_mean():
    seq = np.array([1.0, 2.0, 4.0])
    est = make_estimator("ewma", a=0.5, k=0.0)
    out = [est.update(t) for t in seq]
    assert out == [1.0, 1.5, 2.75]


def test_last_value_with_margin():
    est = make_estimator("last", margin=0.01)
    assert est.update(0.05) == pytest.approx(0.06)


@pytest.mark.parametrize("method,params", [
    ("nope", {}), ("influence", {"beta": -1}), ("window-max", {"window": 0}),
    ("aci", {"alpha": 1.5}), ("ewma", {"a": 0}), ("fixed", {"t_h": 0}),
    ("influence", {"unknown": 1}),
])
def test_bad_method_or_params_raise_config_error(method, params):
    with pytest.raises(ConfigError):
        make_estimator(method, **params)


def test_default_estimator_meets_the_miss_bar_on_unclipped_traces(shared_data):
    ref = shared_data / "reference-traces"
    for name in ("times_500.txt", "roadA_computation_times.csv"):
        times = load_trace(ref / name)
        bounds = run_estimator(times, DEFAULT_ESTIMATOR.method, **DEFAULT_ESTIMATOR.kwargs)
        miss = np.mean(times[1:] > bounds[:-1])
        assert miss <= 0.05, (name, miss)
        # the paper's beta = 2 does not meet the bar: the default is a real improvement
        assert score_trace(times, "influence")["influence"]["miss_rate"] > 0.10


def test_paper_beta_miss_rates_on_unclipped_traces(shared_data):
    ref = shared_data / "reference-traces"
    r = score_trace(load_trace(ref / "times_500.txt"), "influence", beta=2.0)["influence"]
    assert 0.12 <= r["miss_rate"] <= 0.13
