"""The controller side of online actuation estimation: the bound and K_delta put in use per
cycle, the prior restored on reset, the estimator fed from the low-level ticks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from fakes import simulate_steering_log, steering_command

from dartmpc.actuation import make_actuation_estimator
from dartmpc.control.compensation import ActuationTracker, DelayCompensation
from dartmpc.control.model.dynamics import ControllerParams

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


class Minimal(ActuationTracker):
    """The actuation bookkeeping on a compensation and a model of its own (what a
    delay-aware controller wires it to)."""

    def __init__(self, t_a: float) -> None:
        self.params = P
        comp = DelayCompensation("full", t_a=t_a, t_h=1.5, model=P)
        super().__init__(comp, lambda: float(self.params.K_delta), self._set_lag)

    def _set_lag(self, K_delta: float) -> None:
        self.params = replace(self.params, K_delta=K_delta)
        self.compensation.model = self.params


def _feed(ctrl, log):
    for i in range(log.time.size):
        state = np.zeros(7)
        state[3], state[5], state[6] = log.vx[i], log.r[i], log.delta_meas[i]
        ctrl.observe(log.time[i], (log.delta_cmd[i], 0.0), state)


def test_bound_and_lag_are_used_and_reset_restores_the_prior():
    ctrl = Minimal(0.03)
    ctrl.use_estimator(make_actuation_estimator(rate_max=1.2), t_a=True, K_delta=True)
    info = ctrl.apply_estimate()
    assert info["status"] == "warming-up" and ctrl.compensation.t_a == 0.03
    _feed(ctrl, simulate_steering_log(steering_command(6.0), 0.09, 16.0))
    info = ctrl.apply_estimate()
    assert info["status"] == "valid"
    assert 0.09 <= ctrl.compensation.t_a <= 0.11 and ctrl.compensation.t_a == info["t_a_bound_s"]
    assert ctrl.bound_t_a() == ctrl.compensation.t_a     # the speed limits relax to the bound
    assert abs(ctrl.steering_lag() / 16.0 - 1.0) <= 0.1
    assert ctrl.compensation.model.K_delta == ctrl.steering_lag()
    ctrl.reset()
    assert ctrl.compensation.t_a == 0.03 and ctrl.steering_lag() == 11.0


def test_before_the_first_valid_window_only_the_speed_limits_take_the_prior_range_end():
    """Warming up (and invalid before any valid window) the shift keeps the prior's point
    value while the speed limits assume the prior range's upper end; a log without
    excitation keeps it that way (the data never said the delay is smaller)."""
    from dartmpc.actuation.estimators import T_A_RANGE_S
    ctrl = Minimal(0.03)
    ctrl.use_estimator(make_actuation_estimator(rate_max=1.2), t_a=True, K_delta=True)
    info = ctrl.apply_estimate()
    assert info["prior"] and info["t_a_bound_s"] == T_A_RANGE_S[1]
    assert ctrl.compensation.t_a == 0.03 and ctrl.bound_t_a() == T_A_RANGE_S[1]
    flat = simulate_steering_log(np.full(400, 0.01), 0.09, 16.0)
    _feed(ctrl, flat)
    info = ctrl.apply_estimate()
    assert info["status"] == "invalid" and info["t_a_limits_s"] == T_A_RANGE_S[1]
    assert ctrl.compensation.t_a == 0.03
    ctrl.reset()
    assert ctrl.bound_t_a() == 0.03       # reset: nothing applied yet, the told prior
    told = Minimal(0.12)                    # told t_a: the speed limits take what it was told
    assert told.bound_t_a() == 0.12


class _Fixed:
    """An estimator stand-in that reports one estimate."""

    name = "fixed"

    def __init__(self, estimate) -> None:
        self.estimate = estimate

    def update(self, *_) -> None:
        pass

    def reset(self) -> None:
        pass


def test_the_shift_takes_the_whole_bound_only_while_the_estimate_is_changing():
    """A valid estimate (t_a 0.03 s, bound 0.12 s) shifts by the point + SHIFT_SPREAD_S; the
    same one ``changing`` (a delay step in the window) by the whole bound; the speed limits
    take the bound either way."""
    from dartmpc.actuation.estimators import ActuationEstimate
    from dartmpc.control.compensation import SHIFT_SPREAD_S

    for changing, shift in ((False, 0.03 + SHIFT_SPREAD_S), (True, 0.12)):
        ctrl = Minimal(0.03)
        ctrl.use_estimator(_Fixed(ActuationEstimate("valid", 0.03, 0.12, 11.0, 11.0,
                                                    changing=changing)),
                           t_a=True, K_delta=False)
        info = ctrl.apply_estimate()
        assert info["changing"] is changing
        assert ctrl.compensation.t_a == shift and ctrl.bound_t_a() == 0.12


def test_only_the_auto_parts_are_estimated():
    ctrl = Minimal(0.05)
    ctrl.use_estimator(make_actuation_estimator(rate_max=1.2), t_a=False, K_delta=True)
    _feed(ctrl, simulate_steering_log(steering_command(6.0), 0.09, 16.0))
    ctrl.apply_estimate()
    assert ctrl.compensation.t_a == 0.05 == ctrl.bound_t_a()   # told t_a stays
    assert ctrl.steering_lag() != 11.0
    told = Minimal(0.05)
    told.use_estimator(make_actuation_estimator(), t_a=False, K_delta=False)
    assert told.estimator is None and told.apply_estimate() is None


def test_steering_lag_in_use_moves_on_a_5_percent_grid_with_hysteresis():
    from dartmpc.control.compensation import snap_steering_lag
    assert snap_steering_lag(11.3, 11.0) == 11.0          # within 0.75 of a 5 % step: kept
    assert snap_steering_lag(10.7, 11.0) == 11.0
    k = snap_steering_lag(16.0, 11.0)
    assert abs(k / 16.0 - 1.0) <= 0.025 and k != 11.0
    assert snap_steering_lag(16.2, k) == k                 # jitter around it: no new value
    assert snap_steering_lag(float("nan"), 11.0) == 11.0


def test_unmeasured_steering_angle_is_modelled_from_the_commands():
    """No steering-angle sensor (NaN): the controller's actuator model (commands delayed by
    the t_a in use, lag K_delta in use) stands in for it and follows the true angle."""
    from dartmpc.control.compensation import SteeringModel
    t_a, K = 0.05, 11.0
    log = simulate_steering_log(steering_command(6.0), t_a, K)
    model = SteeringModel(1.2)
    est = np.empty(log.time.size)
    for i in range(log.time.size):
        model.update(log.time[i], log.delta_cmd[i], t_a, K)
        est[i] = model.angle
    err = np.abs(est[100:] - log.delta_meas[100:])
    assert np.max(err) <= 0.02 * np.max(np.abs(log.delta_meas))
    ctrl = Minimal(t_a)
    _feed(ctrl, replace(log, delta_meas=np.full(log.time.size, np.nan)))
    assert ctrl.steering_model is not None
    assert abs(ctrl.steering_model.angle - log.delta_meas[-1]) <= 1e-3


def test_the_actuator_watch_estimates_t_a_once_the_actuator_is_later_than_told():
    """Told 0.03 s with the watch armed (no estimator): the actuator as told raises no alarm;
    one 0.2 s later from t = 3 s on (the campaign's actuation_delay fault) is found within
    1 s (a slow, gentle command) and t_a is estimated from then on; no measured angle: no
    alarm, nor in a measurement dropout (the sample repeated); reset drops the estimator and
    arms the watch again."""
    def armed():
        ctrl = Minimal(0.03)
        ctrl.set_actuator(1.2, 2.7)
        ctrl.watch(lambda: make_actuation_estimator(rate_max=1.2, prior_t_a=0.03))
        return ctrl

    u = steering_command(8.0)
    told = armed()
    _feed(told, simulate_steering_log(u, 0.03, 11.0))
    assert told.watching and told.estimator is None and told.alarms == 0
    late_log = simulate_steering_log(u, lambda t: 0.23 if t >= 3.0 else 0.03, 11.0)
    late = armed()
    for i in range(late_log.time.size):
        state = np.zeros(7)
        state[3], state[5], state[6] = late_log.vx[i], late_log.r[i], late_log.delta_meas[i]
        late.observe(late_log.time[i], (late_log.delta_cmd[i], 0.0), state)
        if late.alarms:
            break
    assert late.alarms == 1 and late.estimator is not None and not late.watching
    assert 3.0 < late_log.time[i] <= 4.0
    _feed(late, replace(late_log, time=late_log.time[i + 1:], delta_cmd=late_log.delta_cmd[i + 1:],
                        delta_meas=late_log.delta_meas[i + 1:], r=late_log.r[i + 1:],
                        vx=late_log.vx[i + 1:]))
    late.apply_estimate()
    assert late.compensation.t_a >= 0.2
    late.reset()
    assert late.watching and late.estimator is None and late.compensation.t_a == 0.03
    blind = armed()
    _feed(blind, replace(late_log, delta_meas=np.full(late_log.time.size, np.nan)))
    assert blind.alarms == 0 and blind.estimator is None
    told_log = simulate_steering_log(u, 0.03, 11.0)
    frozen = told_log.delta_meas.copy()
    frozen[300:420] = frozen[300]                  # a 1.2 s measurement dropout
    dropout = armed()
    _feed(dropout, replace(told_log, delta_meas=frozen))
    assert dropout.alarms == 0 and dropout.estimator is None


class _Yaw(_Fixed):
    """A yaw-path estimator stand-in (``signal`` ``yaw``) whose estimate the test sets."""

    signal = "yaw"


def test_the_yaw_path_warm_up_holds_the_speed_on_the_prior_and_leaves_it_at_a_limited_rate():
    """The yaw path's first confirmed fit comes seconds into a flying start. Until then the
    car holds its speed (``warming_up``) and the limits take the prior's point, not the
    prior range's end (main: the cautious brake from 43 m/s, then the first fit's jump; four
    cells told-the-truth laps were lost); then the shift leaves the prior for the fit at
    YAW_SHIFT_SLEW, not in one step, a larger bound is taken by the limits at once (caution
    first) and a smaller one at YAW_LIMITS_SLEW. The angle path is as before: the prior
    range's end until its first fit, then a jump."""
    from dartmpc.actuation.estimators import T_A_RANGE_S, ActuationEstimate
    from dartmpc.control.compensation import SHIFT_SPREAD_S, YAW_LIMITS_SLEW, YAW_SHIFT_SLEW

    prior = ActuationEstimate("warming-up", 0.15, T_A_RANGE_S[1], 11.0, 11.0, prior=True)
    fit = ActuationEstimate("valid", 0.2, 0.25, 11.0, 11.0, fresh=True)
    est = _Yaw(prior)
    ctrl = Minimal(0.15)
    assert not ctrl.warming_up()                     # no estimator: told, nothing held
    ctrl.use_estimator(est, t_a=True, K_delta=True)
    dt, t = 0.05, 0.0
    for _ in range(10):
        ctrl.apply_estimate(t)
        t += dt
    assert ctrl.warming_up()
    assert ctrl.compensation.t_a == 0.15 and ctrl.bound_t_a() == 0.15
    est.estimate = fit
    shifts = []
    for _ in range(40):
        ctrl.apply_estimate(t)
        shifts.append(ctrl.compensation.t_a)
        assert ctrl.bound_t_a() == 0.25              # the larger bound at once
        t += dt
    assert not ctrl.warming_up()
    steps = np.diff([0.15, *shifts])
    assert np.all(steps >= -1e-12) and np.max(steps) <= YAW_SHIFT_SLEW * dt + 1e-12
    assert shifts[0] < 0.2 and abs(shifts[-1] - (0.2 + SHIFT_SPREAD_S)) < 1e-12
    # a tighter bound later: the limits fall to it at a limited rate, never below the shift
    est.estimate = replace(fit, t_a=0.19, t_a_bound=0.2)
    limits = []
    for _ in range(40):
        ctrl.apply_estimate(t)
        limits.append(ctrl.bound_t_a())
        t += dt
    falls = -np.diff([0.25, *limits])
    assert np.all(falls >= -1e-12) and np.max(falls) <= YAW_LIMITS_SLEW * dt + 1e-12
    assert abs(limits[-1] - 0.2) < 1e-12 and abs(ctrl.compensation.t_a - 0.195) < 1e-12
    # the angle path: the prior range's end while warming up, no hold, then a jump
    angle = Minimal(0.03)
    angle.use_estimator(_Fixed(replace(prior, t_a=0.03)), t_a=True, K_delta=True)
    angle.apply_estimate(0.0)
    assert angle.bound_t_a() == T_A_RANGE_S[1] and not angle.warming_up()
    angle.estimator.estimate = fit
    angle.apply_estimate(0.05)
    assert angle.compensation.t_a == 0.2 + SHIFT_SPREAD_S and angle.bound_t_a() == 0.25
    # reset: back to the prior, no slew state carried into the next run
    ctrl.reset()
    est.estimate = fit
    ctrl.apply_estimate(0.0)
    assert ctrl.compensation.t_a == 0.2 + SHIFT_SPREAD_S
