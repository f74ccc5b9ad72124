"""Actuation-delay / steering-lag estimators on logs simulated with the plant's steering."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from fakes import STEER_TICK as H
from fakes import simulate_steering_log as simulate_log
from fakes import steering_command

from dartmpc.actuation import (
    METHODS,
    STATUSES,
    ActuationEstimator,
    ActuationLog,
    make_actuation_estimator,
    run_on_log,
    score_actuation,
)
from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import RACE_CAR


@pytest.mark.parametrize("t_a, K", [(0.0, 11.0), (0.045, 11.0), (0.1, 5.0), (0.137, 20.0),
                                    (0.2, 30.0)])
def test_lag_fit_recovers_known_delay_and_lag(t_a, K):
    log = simulate_log(steering_command(12.0), t_a, K)
    tr = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    assert tr["status"][-1] == "valid"
    assert abs(tr["t_a"][-1] - t_a) <= 0.010
    assert abs(tr["K_delta"][-1] / K - 1.0) <= 0.10
    # the bound covers the truth on every valid window and is not loose
    valid = tr["status"] == "valid"
    assert np.all(tr["t_a_bound"][valid] >= t_a - 1e-9)
    assert np.median(tr["t_a_bound"][valid] - t_a) <= 0.02


def test_step_change_is_tracked_within_two_seconds():
    def t_a(t):
        return 0.03 if t < 10.0 else 0.1

    log = simulate_log(steering_command(20.0, seed=3), t_a, 11.0)
    tr = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    res = score_actuation(tr["t"], tr["status"], tr["t_a"], tr["t_a_bound"], tr["K_delta"],
                          [t_a(x) for x in tr["t"]], 11.0)
    (step,) = res["tracking"]
    assert step["to_s"] == pytest.approx(0.1)
    assert step["settle_s"] is not None and step["settle_s"] <= 2.0
    assert step["bound_covers_s"] is not None and step["bound_covers_s"] <= 2.0
    assert res["t_a_abs_error_ms"] <= 10.0


def test_a_changing_delay_is_flagged_only_while_the_window_disagrees():
    """t_a 0.03 -> 0.1 s at 10 s: at the steady delay the set is the point + a few grid steps
    (not ``changing``); windows holding both delays widen their set above the point: flagged
    (the compensation shifts by the bound then), and no longer once settled on 0.1 s."""
    from dartmpc.actuation.estimators import CHANGE_SPREAD_S

    def t_a(t):
        return 0.03 if t < 10.0 else 0.1

    log = simulate_log(steering_command(20.0, seed=3), t_a, 11.0)
    est = make_actuation_estimator("lag-fit", tick=log.tick, rate_max=RACE_CAR.delta_rate_max)
    seen = []
    for i in range(log.time.size):
        est.update(log.time[i], log.delta_cmd[i], log.delta_meas[i], log.r[i], log.vx[i])
        e = est.estimate
        seen.append((log.time[i], e.status, e.changing, e.t_a_bound - e.t_a))
    before = [s for s in seen if 2.0 <= s[0] < 10.0 and s[1] == "valid"]
    assert before and not any(s[2] for s in before)
    during = [s for s in seen if 10.0 <= s[0] < 12.0]
    assert any(s[2] for s in during)
    assert all(s[3] > CHANGE_SPREAD_S for s in during if s[2])
    assert not any(s[2] for s in seen if s[0] >= 17.0)


@pytest.mark.parametrize("method", [m for m in METHODS if m != "prior"])
def test_no_steering_excitation_is_invalid_never_confident(method):
    rng = np.random.default_rng(1)
    u = 0.01 + 1e-4 * rng.standard_normal(1500)      # holding the wheel on a straight
    log = simulate_log(u, 0.12, 11.0)
    tr = run_on_log(log, method, rate_max=RACE_CAR.delta_rate_max, prior_t_a=0.03)
    assert not np.any(tr["status"] == "valid")
    assert tr["status"][-1] == "invalid"
    assert np.all(tr["t_a"] == 0.03) and np.all(tr["K_delta"] == 11.0)


def test_unresponsive_actuator_is_invalid():
    """An excited command whose measured angle does not follow it identifies nothing."""
    rng = np.random.default_rng(2)
    u = steering_command(10.0)
    y = 0.02 * np.cumsum(rng.standard_normal(u.size)) * 0.05
    log = ActuationLog(np.arange(u.size) * H, u, y, np.zeros(u.size), np.full(u.size, 20.0))
    tr = run_on_log(log, "lag-fit")
    assert not np.any(tr["status"] == "valid")


@pytest.mark.parametrize("t_a", [0.05, 0.15])
def test_rate_limited_steering_is_identified(t_a):
    """A command swinging faster than the actuator's rate limit (what a car on a delay it
    does not know does): the estimate is valid within 10 ms / 10 % and its bound covers the
    truth (the exact per-tick rate-limited lag, else the equation-error fit away from it)."""
    log = simulate_log(steering_command(8.0, amp=0.35), t_a, 11.0)
    assert np.max(np.abs(np.diff(log.delta_meas))) >= 0.95 * RACE_CAR.delta_rate_max * H
    tr = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.6 and tr["status"][-1] == "valid"
    assert abs(tr["t_a"][-1] - t_a) <= 0.010
    assert abs(tr["K_delta"][-1] / 11.0 - 1.0) <= 0.10
    assert np.all(tr["t_a_bound"][valid] >= t_a - 1e-9)


@pytest.mark.parametrize("t_a, K, r_noise", [(0.05, 11.0, 0.0), (0.1, 5.0, 0.005),
                                             (0.15, 11.0, 0.005)])
def test_yaw_rate_estimates_without_steering_angle(t_a, K, r_noise):
    """No steering-angle sensor: the fit on the measured yaw rate (through the linear
    single-track model) recovers t_a within 10 ms and K_delta within 10 %, and its bound
    (with its 0.02 s model margin) covers the truth on every valid window, with and without a
    0.005 rad/s yaw-rate noise."""
    log = simulate_log(steering_command(12.0, amp=0.02), t_a, K)
    rng = np.random.default_rng(4)
    log = replace(log, delta_meas=np.full(log.time.size, np.nan),
                  r=log.r + r_noise * rng.standard_normal(log.time.size))
    tr = run_on_log(log, "lag-fit", vehicle=RACE_CAR)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.6 and tr["status"][-1] == "valid"
    assert abs(tr["t_a"][-1] - t_a) <= 0.010
    assert abs(tr["K_delta"][-1] / K - 1.0) <= 0.10
    assert np.all(tr["t_a_bound"][valid] >= t_a - 1e-9)


def _yaw_log(t_a: float, K: float, T: float = 8.0) -> ActuationLog:
    log = simulate_log(steering_command(T, amp=0.02), t_a, K)
    return replace(log, delta_meas=np.full(log.time.size, np.nan))


def test_the_yaw_paths_default_prior_is_its_own():
    """Without an angle sensor the default prior t_a (the shift until the first confirmed
    fit) is YAW_PRIOR_T_A_S; the angle path keeps the paper's 0.03 s; a prior given is kept
    on both."""
    from dartmpc.actuation.estimators import PRIOR_T_A_S, YAW_PRIOR_T_A_S

    yaw = make_actuation_estimator("lag-fit", signal="yaw", vehicle=RACE_CAR)
    assert yaw.estimate.prior and yaw.estimate.t_a == YAW_PRIOR_T_A_S != PRIOR_T_A_S
    assert make_actuation_estimator("lag-fit").estimate.t_a == PRIOR_T_A_S
    told = make_actuation_estimator("lag-fit", signal="yaw", vehicle=RACE_CAR, prior_t_a=0.04)
    assert told.estimate.t_a == 0.04


def test_yaw_path_leaves_the_prior_only_on_confirmed_windows():
    """The yaw path uses a fit only once YAW_CONFIRM consecutive windows agree (t_a and
    K_delta sets overlapping): it leaves the prior (YAW_PRIOR_T_A_S, the range's end as its
    bound) two refits (0.2 s) later than on the first valid window, and not before."""
    from dartmpc.actuation.estimators import YAW_CONFIRM, YAW_PRIOR_T_A_S

    log = _yaw_log(0.1, 11.0)
    one = run_on_log(log, "lag-fit", vehicle=RACE_CAR, confirm=1)
    tr = run_on_log(log, "lag-fit", vehicle=RACE_CAR)
    first_one = one["t"][np.argmax(one["status"] == "valid")]
    valid = tr["status"] == "valid"
    first = tr["t"][np.argmax(valid)]
    assert valid.any() and first >= first_one + (YAW_CONFIRM - 1) * 0.1 - 1e-9
    before = tr["t"] < first
    assert np.all(tr["t_a"][before] == YAW_PRIOR_T_A_S)
    assert np.all(tr["t_a_bound"][before] == 0.3)
    assert np.all(tr["status"][before] != "valid")


def _braking_yaw_log(seed: int, pedal: float = -0.5) -> ActuationLog:
    """Norisring's flying start: 6 s from 70 m/s at half brake (to 25 m/s), a small
    steering (0.012 rad), no angle sensor; the pedal issued is logged."""
    u = steering_command(6.0, seed=seed, amp=0.012)
    log = simulate_log(u, 0.15, 11.0, v=70.0, pedal=np.full(u.size, pedal))
    return replace(log, delta_meas=np.full(u.size, np.nan))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_yaw_path_under_hard_braking_recovers_delay_and_lag(seed):
    """Half brake from 70 m/s moves load off the rear axle and takes a share of its friction
    ellipse: the yaw model fed the issued pedal (its axles' stiffnesses scaled by the combined
    slip and load transfer, spec sheet only) recovers t_a within 10 ms and K_delta within
    10 % (the prior K_delta, 30 1/s, excluded by the data: the fit's own value), its bound
    covering the truth on every valid window."""
    log = _braking_yaw_log(seed)
    assert log.vx[-1] < 30.0 and log.pedal is not None
    tr = run_on_log(log, "lag-fit", vehicle=RACE_CAR, prior_K_delta=30.0)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.3
    assert abs(tr["t_a"][-1] - 0.15) <= 0.010
    assert abs(tr["K_delta"][-1] / 11.0 - 1.0) <= 0.10
    assert np.all(tr["t_a_bound"][valid] >= 0.15 - 1e-9)


def test_yaw_path_under_hard_braking_needs_the_pedal():
    """The same braking log without its pedal column (the static stiffnesses): K_delta more
    than 20 % off and t_a up to 45 ms off on a valid window -- what the pedal fixes (on
    Norisring the static model fitted K_delta 3.5 1/s, truth 11)."""
    log = _braking_yaw_log(0)
    tr = run_on_log(replace(log, pedal=None), "lag-fit", vehicle=RACE_CAR, prior_K_delta=30.0)
    valid = tr["status"] == "valid"
    assert abs(tr["K_delta"][-1] / 11.0 - 1.0) > 0.2
    assert np.max(np.abs(tr["t_a"][valid] - 0.15)) > 0.03


def test_yaw_model_stiffnesses_follow_the_pedal():
    """No pedal (NaN) or a coasting 0: the spec sheet's stiffnesses. Braking moves load to
    the front and uses the front-biased brake's share of each ellipse (the rear loses more of
    its stiffness than the front); driving the rear-driven car loads the rear and uses its
    ellipse. The values stay positive and finite at a full pedal at any speed."""
    from dartmpc.actuation.estimators import _YawModel

    m = _YawModel(RACE_CAR, 0.01, 3.0)
    assert m.stiffnesses(math.nan, 50.0) == m.stiffnesses(0.0, 50.0) == (RACE_CAR.Cf,
                                                                          RACE_CAR.Cr)
    cf, cr = m.stiffnesses(-0.5, 70.0)
    assert cr / RACE_CAR.Cr < cf / RACE_CAR.Cf and cr < RACE_CAR.Cr
    cf, cr = m.stiffnesses(1.0, 20.0)
    assert cf < RACE_CAR.Cf and cr < RACE_CAR.Cr   # unloaded front; rear's ellipse used
    for p in (-1.0, -5.0, 1.0, 5.0):
        for v in (0.0, 3.0, 80.0):
            assert all(0.0 < c < math.inf for c in m.stiffnesses(p, v))


@pytest.mark.parametrize("prior_K, kept", [(12.0, True), (30.0, False)])
def test_yaw_path_keeps_the_prior_lag_unless_the_data_exclude_it(prior_K, kept):
    """The yaw path's K_delta (8-13 % off on the plant) stays the prior while its widened set
    holds it (a prior 9 % off the true 11 1/s); a prior the data exclude (30 1/s) is left
    for an estimate within 10 %."""
    tr = run_on_log(_yaw_log(0.08, 11.0), "lag-fit", vehicle=RACE_CAR, prior_K_delta=prior_K)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.5
    if kept:
        assert np.all(tr["K_delta"] == prior_K)
    else:
        assert abs(tr["K_delta"][-1] / 11.0 - 1.0) <= 0.10
    assert np.all(tr["t_a_bound"][valid] >= 0.08 - 1e-9)


def test_yaw_path_fit_whose_lag_set_reaches_the_prior_range_end_is_invalid():
    """The yaw path's K_delta set (widened by YAW_K_MARGIN) must lie inside the prior range:
    a window that does not bound K_delta there is not used (on dart-gp such a fit, K 2.5 1/s
    at the range's end, put t_a at 0.045 s with a bound of 0.1 s, truth 0.15 s). The same
    log with the default range is valid."""
    from dartmpc.actuation.estimators import YAW_PRIOR_T_A_S

    log = _yaw_log(0.08, 11.0)
    narrow = run_on_log(log, "lag-fit", vehicle=RACE_CAR, K_delta_range=(9.0, 13.0))
    assert not np.any(narrow["status"] == "valid")
    assert np.all(narrow["t_a"] == YAW_PRIOR_T_A_S)
    assert np.any(run_on_log(log, "lag-fit", vehicle=RACE_CAR)["status"] == "valid")


@pytest.mark.parametrize("t_a, K", [(0.045, 11.0), (0.1, 5.0), (0.137, 20.0)])
def test_lag_fit_under_angle_sensor_noise(t_a, K):
    """A 1 mrad (0.06 deg) steering-angle noise: the output-error fit stays valid, within
    10 ms / 10 % at the end, and its bound covers the truth on >= 97 % of valid windows."""
    log = simulate_log(steering_command(12.0), t_a, K)
    rng = np.random.default_rng(0)
    log = replace(log, delta_meas=log.delta_meas + 0.001 * rng.standard_normal(log.time.size))
    tr = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.8 and tr["status"][-1] == "valid"
    assert abs(tr["t_a"][-1] - t_a) <= 0.010
    assert abs(tr["K_delta"][-1] / K - 1.0) <= 0.10
    assert np.mean(tr["t_a_bound"][valid] >= t_a - 1e-9) >= 0.97
    assert np.max(np.abs(tr["t_a"][valid] - t_a)) <= 0.02


@pytest.mark.parametrize("signal", ["angle", "yaw"])
def test_noisy_log_without_excitation_is_invalid(signal):
    """Holding the wheel on a straight, with sensor noise on the angle (2 mrad) and the yaw
    rate (0.01 rad/s): the noise must not be fitted as a response — never valid."""
    rng = np.random.default_rng(5)
    u = 0.002 + 1e-4 * rng.standard_normal(1500)
    log = simulate_log(u, 0.12, 11.0)
    log = replace(log, delta_meas=log.delta_meas + 0.002 * rng.standard_normal(u.size),
                  r=log.r + 0.01 * rng.standard_normal(u.size))
    if signal == "yaw":
        log = replace(log, delta_meas=np.full(u.size, np.nan))
    tr = run_on_log(log, "lag-fit", vehicle=RACE_CAR, rate_max=RACE_CAR.delta_rate_max,
                    prior_t_a=0.03)
    assert not np.any(tr["status"] == "valid")
    assert np.all(tr["t_a"] == 0.03) and np.all(tr["K_delta"] == 11.0)


# --- the protocol, over the registry ---------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_protocol(method):
    est = make_actuation_estimator(method, prior_t_a=0.04, prior_K_delta=9.0)
    assert isinstance(est, ActuationEstimator) and est.name == method
    e0 = est.estimate
    assert e0.status in STATUSES and e0.t_a == 0.04 and e0.K_delta == 9.0 and e0.prior
    # before any data the only upper bound is the prior range's end (the prior-only method
    # is the told controller: its bound is its value)
    assert e0.t_a_bound == (0.04 if method == "prior" else 0.3)
    log = simulate_log(steering_command(6.0), 0.08, 9.0)
    seen_valid = False
    for i in range(log.time.size):
        est.update(log.time[i], log.delta_cmd[i], log.delta_meas[i], log.r[i], log.vx[i])
        e = est.estimate
        assert e.status in STATUSES
        assert e.t_a_bound >= e.t_a and e.K_delta_low <= e.K_delta
        seen_valid = seen_valid or e.status == "valid"
        assert e.prior == (method == "prior" or not seen_valid)   # the prior until a valid window
        assert all(math.isfinite(v) for v in (e.t_a, e.t_a_bound, e.K_delta, e.K_delta_low))
    est.reset()
    assert est.estimate.t_a == 0.04 and est.estimate.K_delta == 9.0


@pytest.mark.parametrize("bad", [{"window": 0}, {"t_a_range": [0.3, 0.1]}, {"alpha": 2},
                                 {"signal": "yaw"}, {"nope": 1}, {"refit_every": 0.5},
                                 {"linear_share": 0}, {"model_margin": -0.01},
                                 {"min_fit_share": 1.5}, {"confirm": 0}])
def test_bad_parameters_are_config_errors(bad):
    with pytest.raises(ConfigError):
        make_actuation_estimator("lag-fit", **bad)


def test_unknown_method():
    with pytest.raises(ConfigError, match="known"):
        make_actuation_estimator("magic")


def _first_valid(tr) -> float | None:
    valid = np.flatnonzero(tr["status"] == "valid")
    return None if valid.size == 0 else float(tr["t"][valid[0]])


@pytest.mark.parametrize("t_a", [0.03, 0.2])
def test_rest_start_fits_before_the_largest_delays_history(t_a):
    """A controller's run starts with the actuator at rest: taking the history before the
    first tick as the first measured angle (``rest_start``), the first valid window comes
    after ``min_window`` (0.52 s) instead of ``min_window`` + the largest candidate delay
    (0.82 s), exact. On the angle path at a true 0.2 s (dart-gp, seed 0) the 0.82 s warm-up
    on the 0.03 s prior built the swing that ended in a boundary violation."""
    log = simulate_log(steering_command(3.0, seed=1), t_a, 11.0)
    rest = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max, rest_start=True)
    plain = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    first, later = _first_valid(rest), _first_valid(plain)
    assert first is not None and first <= 0.55
    assert later is not None and later >= 0.8
    i = int(np.flatnonzero(rest["status"] == "valid")[0])
    assert abs(rest["t_a"][i] - t_a) <= 0.010
    valid = rest["status"] == "valid"
    assert np.all(rest["t_a_bound"][valid] >= t_a - 1e-9)
    # once the real history suffices the assumed one is not used: the same estimates
    late = rest["t"] >= 0.82
    assert np.array_equal(rest["t_a"][late], plain["t_a"][late])


@pytest.mark.parametrize("t_a", [0.05, 0.2])
def test_rest_start_on_a_log_cut_mid_motion_is_never_confidently_wrong(t_a):
    """The assumption broken: a log cut 4 s into a run (the actuator moving, its pending
    commands unknown). A fit on the assumed history whose delay the moving angle contradicts
    is dropped: no valid window's bound misses the truth."""
    log = simulate_log(steering_command(10.0, seed=2, amp=0.06), t_a, 11.0)
    k = round(4.0 / H)
    cut = ActuationLog(log.time[k:] - log.time[k], log.delta_cmd[k:], log.delta_meas[k:],
                       log.r[k:], log.vx[k:], "cut")
    tr = run_on_log(cut, "lag-fit", rate_max=RACE_CAR.delta_rate_max, rest_start=True)
    valid = tr["status"] == "valid"
    assert valid.any()
    assert np.all(tr["t_a_bound"][valid] >= t_a - 1e-9)
    assert np.all(np.abs(tr["t_a"][valid] - t_a) <= 0.010)


@pytest.mark.parametrize("seed", [0, 3])
def test_rest_start_under_angle_noise_is_never_later(seed):
    """1 mrad on the measured angle: the angle check may drop the fits on the assumed
    history (the noise moves the angle by more than ``rest_tol``), never making the first
    valid window later than without it; from the first tick whose real history suffices the
    estimates are those without it (the same refit ticks)."""
    base = simulate_log(steering_command(3.0, seed=1), 0.2, 11.0)
    rng = np.random.default_rng(seed)
    log = ActuationLog(base.time, base.delta_cmd,
                       base.delta_meas + rng.normal(0.0, 0.001, base.time.size), base.r,
                       base.vx, "noisy")
    rest = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max, rest_start=True)
    plain = run_on_log(log, "lag-fit", rate_max=RACE_CAR.delta_rate_max)
    first, later = _first_valid(rest), _first_valid(plain)
    assert first is not None and later is not None and first <= later
    late = rest["t"] >= 0.82
    assert np.array_equal(rest["t_a"][late], plain["t_a"][late])
    assert np.array_equal(rest["status"][late], plain["status"][late])


def test_rest_start_only_on_the_angle_path_and_typed():
    from dartmpc.actuation.estimators import LagFit

    assert LagFit(rest_start=True).rest_start
    assert not LagFit(rest_start=True, signal="yaw", vehicle="race-car").rest_start
    with pytest.raises(ConfigError):
        LagFit(rest_start="yes")
