"""Delay compensation: the initial-state shift and the plan time stamps of each mode.

A high-level cycle starts at time ``t`` with the measured controller state ``x(t)``. Its plan
becomes available at ``t + t_c`` (unknown in advance; bounded by the estimator's ``t̂_c``), and a
command issued by the low-level loop at ``τ`` acts on the plant at ``τ + t_a``. The modes
(docs/architecture.md, "Time model"):

========== ========================= ======================= ===================== ==========
mode       optimise from             ū_0 issued at           x̄_0 is the state at   actuator
========== ========================= ======================= ===================== ==========
none       x(t)                      arrival (t + t_c)       arrival               no model
fixed      x̂(t + t_h)                t + t_h (wait)          t + t_h               no model
computation x̂(t + t̂_c)              t + t̂_c                t + t̂_c              no model
full       x̂(t + t̂_c + t_a)        t + t̂_c                t + t̂_c + t_a        lag state
========== ========================= ======================= ===================== ==========

``x̂(t + d)`` is predicted by integrating the controller's own nonlinear model from ``x(t)``
under the commands already in the buffer — the plant receives at ``τ`` the command issued at
``τ − t_a`` — including a fractional last step (paper, "Delay-aware robust tube MPC"). "No
model" of the actuator means the model's steering lag is replaced by a fast one
(:data:`FAST_K_DELTA`), i.e. the controller assumes the steering follows its command at once.
In ``fixed`` mode (Su et al. 2013) the high-level cycle runs on the fixed period ``t_h``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Observation
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    ControllerParams,
    KappaSpec,
    TrackCurvature,
    compiled_model_args,
    compiled_replay,
    compiled_replay_inputs,
    compiled_shift,
    rollout,
)
from dartmpc.control.modes import COMPENSATION_MODES
from dartmpc.errors import ConfigError
from dartmpc.runtime.buffer import TIME_EPS, PlanBuffer, nominal_state
from dartmpc.runtime.law import UNDERRUN_BRAKE, issue

MODES = COMPENSATION_MODES

#: Steering bandwidth (1/s) of the controller model when the actuator lag is not modelled.
FAST_K_DELTA = 100.0

#: With t_a estimated online the compensation shifts by the estimator's upper bound, but by
#: at most this much (s; the estimator's grid step) beyond its point estimate: a wide
#: confidence set (the yaw-rate path) over-shifting is a wrong delay too; the
#: delay-dependent limits take the whole bound. An estimate that is ``changing`` (the angle
#: path's set widened by newest ticks that disagree with the point) is shifted by its whole
#: bound.
SHIFT_SPREAD_S = 0.005

#: On the yaw-rate path (no steering-angle sensor) the shift moves to a new estimate at at
#: most this rate (s of delay per s): its first confirmed fit arrives a second or more into
#: a flying start, when the car may be swinging, and a jump of the shift there (0.1 -> 0.2 s
#: at Norisring) came with a spin. The delay-dependent limits take a larger bound at once.
#: See ``docs/tuning.md``, "Online actuation estimation".
YAW_SHIFT_SLEW = 0.1
#: On the yaw-rate path the t_a the delay-dependent limits assume falls to a new, smaller
#: bound at at most this rate (s per s; a larger bound is taken at once): relaxed at once,
#: the speed reference's step put full throttle on a car still swinging at 60 m/s
#: (Norisring).
YAW_LIMITS_SLEW = 0.05

WATCH_RESIDUAL_RAD = 0.02
"""Actuator watch (:meth:`ActuationTracker.watch`): the filtered gap (rad) between the measured
steering angle and the told actuator model's beyond which the actuator is not the one told."""
WATCH_TAU_S = 0.1
"""Actuator watch: time constant (s) of the gap's filter."""


def model_params_for(mode: str, identified: ControllerParams) -> ControllerParams:
    """The controller-model parameters a mode uses (the lag only in ``full``)."""
    check_mode(mode)
    return identified if mode == "full" else replace(identified, K_delta=FAST_K_DELTA)


def check_mode(mode: str) -> str:
    """Return ``mode`` or raise ConfigError naming the valid modes."""
    if mode not in MODES:
        raise ConfigError(f"unknown compensation mode {mode!r} (use one of {', '.join(MODES)})")
    return mode


@dataclass(frozen=True)
class Shift:
    """Result of :meth:`DelayCompensation.shift`."""

    x_init: NDArray      # controller state the optimisation starts from
    t_start: float | None  # when ū_0 is issued (None: when the plan arrives)
    t_x0: float | None   # time at which the plant should be in x̄_0 (None: on arrival)
    horizon: float       # the shift d (s): x_init = x̂(t + d)
    x_start: NDArray | None = None  # x̂(t_start), the predicted state when ū_0 is issued
                                    # (None: x_init, i.e. t_x0 = t_start)

    @property
    def lead(self) -> float:
        """t_x0 − t_start (s): how far x̄_0 lies after the issue of ū_0 (t_a in ``full``)."""
        return 0.0 if self.t_x0 is None or self.t_start is None else self.t_x0 - self.t_start


class DelayCompensation:
    """Initial-state shift and time stamps for one mode (see the module docstring).

    ``t_a``: actuation processing delay the controller assumes (s); ``t_h``: the fixed mode's
    period (s); ``model``: the controller-model parameters used for the prediction; ``step``:
    the low-level period (s) the prediction replays; ``s_period``: lap length (m) of a closed
    reference (``s`` errors are wrapped to ±L/2), None on open ones; ``pedal_gains``: model
    pedal per unit of the car's pedal (drive, brake) — plans carry the car's pedal, the model
    integrates ``K_p`` times its own (Plan A maps with the identified drive / brake gains).

    The prediction replays what the low-level loop sends (:func:`dartmpc.runtime.law.issue`
    on ``history``, a :class:`~dartmpc.runtime.buffer.PlanBuffer` of the plans this
    controller sent, at their expected arrival): ``ū(τ) + K (x(τ) − x̄(τ))`` for plans that
    carry ``K`` and ``x``, clipped to ±δ_max of the model and the pedal range, braking past
    the end of a plan, with ``x(τ)`` the predicted state for ``τ ≥ t`` and the measured error
    ``x(t) − x̄(t)`` for the commands already in flight (issued before ``t``). Ignoring that feedback makes the predicted
    ``x_init`` miss exactly the correction the tube applies, and each new plan then restarts
    from a state the car is not in (a cycle-to-cycle oscillation of the ancillary loop).
    """

    def __init__(self, mode: str, *, t_a: float, t_h: float, model: ControllerParams,
                 step: float = 0.01, s_period: float | None = None,
                 pedal_gains: tuple[float, float] = (1.0, 1.0)) -> None:
        self.mode = check_mode(mode)
        if t_a < 0 or t_h <= 0:
            raise ConfigError(f"delays must be t_a >= 0 and t_h > 0 (got t_a={t_a}, t_h={t_h})")
        self.t_a, self.t_h, self.model, self.step = float(t_a), float(t_h), model, step
        self.s_period = s_period
        self.pedal_gains = (float(pedal_gains[0]), float(pedal_gains[1]))
        self._gains = np.array(self.pedal_gains)   # as the compiled replay takes them
        self.history = PlanBuffer(table_nx=MODEL.nx)   # its table: the compiled look-ups'

    @property
    def cycle_period(self) -> float | None:
        """Fixed high-level period (fixed mode) or None (next cycle when the previous ends)."""
        return self.t_h if self.mode == "fixed" else None

    def shift(self, t: float, x_meas: NDArray, bound_c: float, kappa: KappaSpec,
              u_hold: NDArray) -> Shift:
        """Predicted initial state and time stamps for a cycle starting at ``t``.

        ``bound_c``: the computation-time bound t̂_c in use (s); ``kappa``: curvature of the
        reference as a callable κ(s) (or constant); ``u_hold``: command assumed where the
        buffer has none (its steering is held, zero pedal as the low-level loop; e.g. the
        current steering at start-up).
        """
        self.history.lookup(t - self.t_a, prune=True)   # no query of this cycle goes earlier
        if self.mode == "none":
            return Shift(np.asarray(x_meas, dtype=float), None, None, 0.0)
        if self.mode == "fixed":
            d, t_start, lag = self.t_h, t + self.t_h, 0.0
        elif self.mode == "computation":
            d, t_start, lag = bound_c, t + bound_c, 0.0
        else:
            both = self._compiled_shift(t, x_meas, bound_c, kappa, u_hold)
            if both is not None:
                x_start, x_init = both
            else:
                x_start = self.predict(t, x_meas, bound_c, kappa, u_hold, self.t_a)
                x_init = self.predict(t + bound_c, x_start, self.t_a, kappa, u_hold, self.t_a)
            return Shift(x_init, t + bound_c, t + bound_c + self.t_a, bound_c + self.t_a,
                         x_start)
        x_init = self.predict(t, x_meas, d, kappa, u_hold, lag)
        return Shift(x_init, t_start, t + d, d)

    def _compiled_shift(self, t: float, x_meas: NDArray, bound_c: float, kappa: KappaSpec,
                        u_hold: NDArray) -> tuple[NDArray, NDArray] | None:
        """``full`` mode's two predictions (``x̂(t + t̂_c)``, then ``x̂(t + t̂_c + t_a)`` from it,
        each :meth:`predict` with the lag ``t_a``) in one compiled call
        (:func:`dartmpc.control.model.kernels.shift_predictions` on the buffer's packed
        table): the same states bit for bit (tested); None where that call cannot run (no
        ``fast`` extra, a curvature without spline tables, a non-finite delay): then the two
        :meth:`predict` calls."""
        kernel = compiled_shift()
        if (kernel is None or compiled_replay() is None or compiled_replay_inputs() is None
                or not isinstance(kappa, TrackCurvature) or kappa.tables is None
                or not (math.isfinite(bound_c) and math.isfinite(self.t_a))):
            return None
        x = np.asarray(x_meas, dtype=float).reshape(MODEL.nx)
        plans, U, X, Ks, R = self.history.table.arrays()
        out = np.empty((2, MODEL.nx))
        pv, sat, comb = compiled_model_args(self.model)
        kernel(float(t), np.ascontiguousarray(x), float(bound_c), self.t_a, self.t_a,
               self.step, plans, U, X, Ks, R, float(u_hold[0]), self.model.delta_max,
               -UNDERRUN_BRAKE, self._gains, self.s_period or -1.0, TIME_EPS, *kappa.tables,
               pv, sat, comb, out)
        return out[0], out[1]

    def predict(self, t: float, x: NDArray, d: float, kappa: KappaSpec, u_hold: NDArray,
                lag: float | None = None) -> NDArray:
        """Controller state at ``t + d`` under the buffered commands (plant sees ``τ − lag``)."""
        lag = self.t_a if lag is None else lag
        x = np.asarray(x, dtype=float).reshape(MODEL.nx)
        if d <= 0:
            return x
        h = self.step
        n = max(1, math.ceil(d / h - 1e-9))
        e_now = self._error(x, t)
        hold = float(u_hold[0])
        kernel = compiled_replay()
        if kernel is not None and isinstance(kappa, TrackCurvature) and kappa.tables is not None:
            return self._predict_compiled(kernel, t, x, d, kappa, hold, lag, n, e_now)
        X = [x]
        for i in range(n):
            tau = t + i * h - lag
            u = self._sent(tau, e_now if tau < t - TIME_EPS else None, t, X, hold)
            hold = float(u[0])
            u[1] *= self.pedal_gains[0] if u[1] >= 0 else self.pedal_gains[1]
            dur = min(h, d - i * h)
            X.append(rollout(X[-1], u[None], kappa, self.model, dur)[-1])
        return X[-1]

    def _predict_compiled(self, kernel, t: float, x: NDArray, d: float, kappa: TrackCurvature,
                          hold: float, lag: float, n: int, e_now: NDArray | None) -> NDArray:
        """:meth:`predict` with the replay compiled (extra ``fast``,
        :func:`dartmpc.control.model.kernels.replay_steps`): the plans in force at the n ticks
        looked up (the buffer's rules; :meth:`_replay_inputs`, compiled too when it can be),
        the law and the RK4 steps in one call."""
        lookups = compiled_replay_inputs()
        if lookups is None:
            kind, ubar, K, xbar, prange = self._replay_inputs(t, lag, n, e_now)
        else:
            kind, ubar, K, xbar, prange = self._compiled_replay_inputs(lookups, t, lag, n,
                                                                       e_now)
        X = np.empty((n + 1, MODEL.nx))
        pv, sat, comb = compiled_model_args(self.model)
        kernel(x, t, self.step, d, lag, kind, ubar, K, xbar, prange,
               _ZERO_STATE if e_now is None else e_now, hold, self.model.delta_max,
               -UNDERRUN_BRAKE, self._gains, self.s_period or -1.0, TIME_EPS,
               *kappa.tables, pv, sat, comb, X)
        return X[-1]

    def _replay_inputs(self, t: float, lag: float, n: int, e_now: NDArray | None
                       ) -> tuple[NDArray, ...]:
        """The compiled replay's per-tick inputs ``(kind, ubar, K, xbar, prange)`` for the n
        ticks ``τ = t + i step − lag``: the plan in force at each (``PlanBuffer.lookup``), its
        command, gain, pedal bounds and nominal state (``nominal_state``); the reference of
        :meth:`_compiled_replay_inputs`."""
        from dartmpc.control.model import kernels as kn

        h = self.step
        kind = np.full(n, kn.NO_PLAN, dtype=np.int64)
        ubar = np.zeros((n, 2))
        K = np.zeros((n, MODEL.nu, MODEL.nx))
        xbar = np.zeros((n, MODEL.nx))
        prange = np.empty((n, 2))
        prange[:, 0], prange[:, 1] = -np.inf, np.inf
        lookup = self.history.lookup
        for i in range(n):
            tau = t + i * h - lag
            slot = lookup(tau)
            if slot is None:
                continue
            entry, k, frac = slot
            if k >= entry.n or entry.stale:   # the law brakes on both (runtime.law)
                kind[i] = kn.UNDERRUN
                continue
            ubar[i] = entry.u[k]
            if entry.K is None:
                kind[i] = kn.OPEN
            else:
                if entry.pedal_range is not None:
                    prange[i] = entry.pedal_range[k]
                K[i] = entry.K
                if tau < t - TIME_EPS:
                    kind[i] = kn.OPEN if e_now is None else kn.FLIGHT
                else:
                    kind[i] = kn.PREDICTED
                    xbar[i] = nominal_state(entry, k, frac)
        return kind, ubar, K, xbar, prange

    def _compiled_replay_inputs(self, lookups, t: float, lag: float, n: int,
                                e_now: NDArray | None) -> tuple[NDArray, ...]:
        """:meth:`_replay_inputs` in one compiled call
        (:func:`dartmpc.control.model.kernels.replay_inputs` on the buffer's packed table,
        :class:`~dartmpc.runtime.buffer.PlanTable`, kept up to date as plans enter and
        leave): the same arrays bit for bit (tested)."""
        plans, U, X, Ks, R = self.history.table.arrays()
        kind = np.empty(n, dtype=np.int64)
        ubar = np.empty((n, 2))
        K = np.empty((n, MODEL.nu, MODEL.nx))
        xbar = np.empty((n, MODEL.nx))
        prange = np.empty((n, 2))
        lookups(t, self.step, lag, e_now is not None, TIME_EPS, plans, U, X, Ks, R, kind,
                ubar, K, xbar, prange)
        return kind, ubar, K, xbar, prange

    def nominal_command(self, tau: float, u_hold: NDArray) -> NDArray:
        """The nominal command [δ, car pedal] the low-level loop issues at ``tau`` without the
        tube feedback (``u_hold``'s steering held where the buffer has none or runs out)."""
        d, p, _ = issue(self.history.lookup(tau), None, float(u_hold[0]),
                        delta_max=self.model.delta_max)
        return np.array([d, p])

    def _error(self, x: NDArray, tau: float) -> NDArray | None:
        """x − x̄(τ) of the plan in force at τ (None without tube feedback)."""
        slot = self.history.lookup(tau)
        if slot is None or slot[0].K is None:
            return None
        e = x - nominal_state(*slot)
        if self.s_period is not None:
            L = self.s_period
            e[MODEL.index.S] = (e[MODEL.index.S] + 0.5 * L) % L - 0.5 * L
        return e

    def _sent(self, tau: float, e_flight: NDArray | None, t: float, X: list[NDArray],
              hold: float) -> NDArray:
        """Command [δ, car pedal] the low-level loop issues at ``tau`` (predicted)."""

        def error(entry, k, frac):
            if tau < t - TIME_EPS:
                return e_flight
            # the predicted state at tau (X[j] is at t + j step), interpolated
            q = (tau - t) / self.step
            j = min(math.floor(q + TIME_EPS / self.step), len(X) - 1)
            xq = X[j] if j + 1 >= len(X) else X[j] + (q - j) * (X[j + 1] - X[j])
            return self._error(xq, tau)

        d, p, _ = issue(self.history.lookup(tau), error, hold, delta_max=self.model.delta_max)
        return np.array([d, p])


_ZERO_STATE = np.zeros(MODEL.nx)   # no measured in-flight error (the compiled replay reads it)


def issue_time_states(X: NDArray, x_start: NDArray, lead: float, dt: float) -> NDArray:
    """Nominal states on the command-issue grid ``t_start + k dt`` (k = 0..N) for the low level.

    ``X`` (N+1, 7): the optimised states, ``X[k]`` at ``t_start + lead + k dt`` (``lead`` =
    t_x0 − t_start, s); ``x_start``: the predicted state at ``t_start``. The low-level loop
    compares the measured state at τ with x̄(τ) (Plan contract: ``x[k]`` at ``t_start + k
    dt``); feeding it the states ``lead`` seconds ahead would turn every nominal rate (e.g.
    v_x · t_a of ``s``) into a spurious tracking error. Piecewise-linear in time through
    ``x_start`` and ``X``; ``lead = 0`` returns ``X`` unchanged.
    """
    X = np.asarray(X, dtype=float)
    if lead <= 0.0:
        return X
    j, j1, den, off, exact, past = _issue_grid(X.shape[0], float(lead), float(dt))
    x_src = np.empty((X.shape[0] + 1, MODEL.nx))
    x_src[0], x_src[1:] = np.asarray(x_start, dtype=float).reshape(MODEL.nx), X
    lo = x_src[j]   # (j, j1: slices where the intervals are consecutive, the usual case)
    out = (x_src[j1] - lo) / den * off + lo
    if exact.size:
        out[exact] = lo[exact]
    if past.size:
        out[past] = x_src[-1]
    return out


@lru_cache(maxsize=16)
def _issue_grid(n: int, lead: float, dt: float) -> tuple[NDArray, ...]:
    """What :func:`issue_time_states` interpolates with on ``n`` states, ``lead`` and ``dt``
    (s) — the arithmetic of ``np.interp`` on every column at once: per output time the source
    interval ``j`` (``t_src[j] <= t < t_src[j + 1]``) and ``j + 1``, the interval's length
    and the offset into it (columns), where ``t`` is a source time exactly (the source state
    as it is) and where it is past the last one (the last state), as row indices."""
    t_src = np.concatenate([[0.0], lead + dt * np.arange(n)])
    t_out = dt * np.arange(n)
    j = np.minimum(np.searchsorted(t_src, t_out, side="right") - 1, n - 1)
    den, off = (t_src[j + 1] - t_src[j])[:, None], (t_out - t_src[j])[:, None]
    exact, past = np.flatnonzero(t_out == t_src[j]), np.flatnonzero(t_out >= t_src[-1])
    if n and np.array_equal(j, np.arange(j[0], j[0] + n)):   # the same rows, as views
        return slice(j[0], j[0] + n), slice(j[0] + 1, j[0] + n + 1), den, off, exact, past
    return j, j + 1, den, off, exact, past


#: Ratio of neighbouring K_delta values the controllers switch between with ``auto``.
K_DELTA_STEP = 1.05


def snap_steering_lag(K_est: float, K_used: float) -> float:
    """The K_delta (1/s) to use given the estimate ``K_est`` and the one in use ``K_used``:
    ``K_used`` while the estimate stays within 0.75 grid steps of it (hysteresis), else the
    estimate snapped to the grid K_DELTA_STEP^n (so a drifting estimate visits few values,
    each of which may rebuild the tube)."""
    if not (math.isfinite(K_est) and K_est > 0):
        return K_used
    step = math.log(K_DELTA_STEP)
    if K_used > 0 and abs(math.log(K_est / K_used)) <= 0.75 * step:
        return K_used
    return round(math.exp(round(math.log(K_est) / step) * step), 3)


class SteeringModel:
    """The controller's own model of its steering actuator, for a car without a
    steering-angle sensor: the commands issued at the low-level ticks act ``t_a`` s later
    and the angle follows delta_a' = clip(K_delta (u - delta_a), +-rate_max) (the t_a and
    K_delta the controller uses at each tick). ``angle`` is None before the first tick."""

    def __init__(self, rate_max: float = math.inf) -> None:
        self.rate_max = float(rate_max)
        self.reset()

    def reset(self) -> None:
        self._queue: deque[tuple[float, float]] = deque()
        self.angle: float | None = None
        self._t: float | None = None

    def update(self, t: float, u: float, t_a: float, K_delta: float) -> None:
        """Advance to tick ``t`` (s), then record the command ``u`` (rad) issued at it."""
        if self._t is None:
            self.angle = float(u)          # a first guess: the actuator settled on it
        else:
            h = t - self._t
            due = self._t - t_a + TIME_EPS   # commands issued by then act on [t_prev, t)
            q = self._queue
            while len(q) > 1 and q[1][0] <= due:
                q.popleft()
            if q and q[0][0] <= due and h > 0:
                step = -math.expm1(-K_delta * h) * (q[0][1] - self.angle)
                lim = self.rate_max * h
                self.angle += max(-lim, min(lim, step))
        self._queue.append((float(t), float(u)))
        self._t = float(t)


class ActuationTracker:
    """The actuation bookkeeping of a delay-aware controller, a part it owns
    (:attr:`~dartmpc.control.delay_aware.DelayAwareController.actuation`): the online actuation
    estimate put in use each cycle (t_a in s, K_delta in 1/s), the model of an unmeasured
    steering angle (rad) and the t_a the delay-dependent limits assume.

    Args:
        compensation: the controller's :class:`DelayCompensation` (its ``t_a`` is set here).
        steering_lag: returns the K_delta (1/s) the controller's model of the real actuator
            uses.
        set_steering_lag: puts a K_delta (1/s) in use in the controller's model (and the
            compensation's prediction).
    """

    def __init__(self, compensation: DelayCompensation, steering_lag: Callable[[], float],
                 set_steering_lag: Callable[[float], None]) -> None:
        self.compensation = compensation
        self.steering_lag = steering_lag
        self.set_steering_lag = set_steering_lag
        #: Online estimator of (t_a, K_delta) (:mod:`dartmpc.actuation`), or None: the
        #: controller uses the values it was told. Set by :meth:`use_estimator`.
        self.estimator: Any = None
        self._auto_t_a = self._auto_K = False
        self._prior = (float(compensation.t_a), float(steering_lag()))
        #: The actuator model that stands in for an unmeasured steering angle (NaN in the
        #: observation), created at the first tick seen; see :meth:`complete_observation`.
        self.steering_model: SteeringModel | None = None
        self._rate_max = math.inf
        self._wheelbase: float | None = None
        #: t_a (s) the delay-dependent limits assume while t_a is estimated (:meth:`bound_t_a`).
        self._bound_t_a: float | None = None
        #: Time (s) of the last cycle whose shift was set by :meth:`apply_estimate` (the yaw
        #: path's slew, :data:`YAW_SHIFT_SLEW`).
        self._t_applied: float | None = None
        #: The actuator watch (:meth:`watch`): the estimator to start on an alarm, the told
        #: actuator's model, the filtered gap (rad) and its time (s); ``alarms`` counted.
        self._make_estimator: Callable[[], Any] | None = None
        self._watch_model: SteeringModel | None = None
        self._gap, self._gap_t = 0.0, None
        self._last_angle = math.nan
        self.alarms = 0
        self.max_gap = 0.0

    def set_actuator(self, rate_max: float, wheelbase: float) -> None:
        """The steering rate limit (rad/s) and wheelbase (m) of the controller's car, for
        the model of an unmeasured steering angle."""
        self._rate_max, self._wheelbase = float(rate_max), float(wheelbase)

    def watch(self, make_estimator: Callable[[], Any]) -> None:
        """Check the told actuator on the measured steering angle: each tick the told
        actuator's model (:class:`SteeringModel`, the told t_a and K_delta, the rate limit of
        :meth:`set_actuator`) is advanced on the issued commands and its angle compared with
        the measured one (a sample repeating the last one exactly — a measurement dropout —
        is not compared); when the gap, filtered over :data:`WATCH_TAU_S`, exceeds
        :data:`WATCH_RESIDUAL_RAD` the actuator is not the one told (a longer delay: the
        campaign's actuation_delay fault) and t_a is estimated from then on with
        ``make_estimator()`` (:meth:`use_estimator`; counted in :attr:`alarms`). Without a
        measured angle (NaN) there is nothing to compare: no alarm."""
        self._make_estimator = make_estimator
        self._watch_model = SteeringModel(self._rate_max)
        self._gap, self._gap_t = 0.0, None

    @property
    def watching(self) -> bool:
        """Whether the actuator watch runs (armed and no estimator in use yet)."""
        return self._watch_model is not None and self.estimator is None

    def _check_actuator(self, t: float, u: float, measured: float) -> None:
        m = self._watch_model
        m.update(t, u, float(self.compensation.t_a), float(self.steering_lag()))
        frozen, self._last_angle = measured == self._last_angle, measured
        if frozen or not math.isfinite(measured) or m.angle is None:
            return   # a repeated sample (a measurement dropout) or no angle: nothing to check
        if self._gap_t is not None and t > self._gap_t:
            w = -math.expm1(-(t - self._gap_t) / WATCH_TAU_S)
            self._gap += w * (abs(measured - m.angle) - self._gap)
            self.max_gap = max(self.max_gap, self._gap)
        self._gap_t = t
        if self._gap > WATCH_RESIDUAL_RAD:
            self.alarms += 1
            self.use_estimator(self._make_estimator(), t_a=True, K_delta=False)

    def watch_counters(self) -> dict[str, float] | None:
        """``alarms`` of the actuator watch and the largest filtered gap ``max_gap_rad``
        (rad); None when no watch was armed."""
        if self._make_estimator is None:
            return None
        return {"alarms": self.alarms, "max_gap_rad": self.max_gap}

    def use_estimator(self, estimator: Any, *, t_a: bool, K_delta: bool) -> None:
        """Estimate the actuation delay (``t_a``) and / or the steering lag (``K_delta``)
        online with ``estimator``: every cycle the compensation shifts by its upper bound on
        t_a and the model takes its K_delta (see :meth:`apply_estimate`)."""
        self.estimator = estimator if (t_a or K_delta) else None
        self._auto_t_a, self._auto_K = bool(t_a), bool(K_delta)
        self._prior = (self.compensation.t_a, self.steering_lag())

    def reset(self) -> None:
        """Back to the prior t_a and K_delta; the estimator forgets its samples (one started
        by the actuator watch is dropped and the watch armed again)."""
        if self.steering_model is not None:
            self.steering_model.reset()
        if self._watch_model is not None:
            self._watch_model.reset()
            self._gap, self._gap_t = 0.0, None
            if self.estimator is not None:
                self.compensation.t_a = self._prior[0]
                self.estimator, self._auto_t_a, self._bound_t_a = None, False, None
        if self.estimator is None:
            return
        self.estimator.reset()
        self._bound_t_a = self._t_applied = None
        t_a, K = self._prior
        self.compensation.t_a = t_a
        if K != self.steering_lag():
            self.set_steering_lag(K)

    def observe(self, t: float, u: tuple[float, float], state: NDArray) -> None:
        """One low-level tick at ``t`` (s): the issued command ``u`` = (δ rad, pedal) and the
        measured plant state (PlantState layout: δ_a, yaw rate, v_x) for the estimator; where
        the steering angle is not measured (NaN) the actuator model advances as well."""
        if self.watching:
            self._check_actuator(t, float(u[0]), float(state[6]))
        if self.estimator is not None:
            self.estimator.update(t, float(u[0]), float(state[6]), float(state[5]),
                                  float(state[3]), float(u[1]))
        if not math.isfinite(float(state[6])):
            if self.steering_model is None:
                self.steering_model = SteeringModel(self._rate_max)
            est = self.estimator
            t_a = (float(est.estimate.t_a) if est is not None and self._auto_t_a
                   else float(self.compensation.t_a))
            self.steering_model.update(t, float(u[0]), t_a, float(self.steering_lag()))

    def complete_observation(self, obs: Observation) -> Observation:
        """``obs`` with an unmeasured steering angle (NaN) replaced by the actuator model's
        (before the first tick: the kinematic angle of the measured yaw rate and speed)."""
        st = np.asarray(obs.state, dtype=float)
        if st.size < 7 or math.isfinite(float(st[6])):
            return obs
        m = self.steering_model
        if m is not None and m.angle is not None:
            delta = m.angle
        else:
            vx, r = float(st[3]), float(st[5])
            L = self._wheelbase
            delta = (math.atan(L * r / vx) if L is not None and math.isfinite(vx * r) and vx > 1.0
                     else 0.0)
        st = st.copy()
        st[6] = delta
        return replace(obs, state=st)

    def apply_estimate(self, t: float | None = None) -> dict[str, Any] | None:
        """Put the estimator's values in use for this cycle: t_a = its upper bound, at most
        ``SHIFT_SPREAD_S`` beyond the point estimate (the shift and the issue-time states
        follow it; the whole bound while the estimate is ``changing``), K_delta (snapped to a 5 % grid with hysteresis,
        :func:`snap_steering_lag`: a new K_delta rebuilds the tube, an estimate jittering by a
        few per cent must not) into the model via ``set_steering_lag``. While the estimate is
        still the prior (no valid window yet) the shift takes the prior's point value and
        the delay-dependent limits take the bound — the prior range's upper end
        (:meth:`bound_t_a`): shifting by a delay the data have not shown is a wrong delay,
        driving slower is not (``docs/tuning.md``, "Online actuation estimation").
        On the yaw-rate path (an estimator with ``signal`` ``yaw``) the shift moves to that
        value at at most :data:`YAW_SHIFT_SLEW` from the one in use at the previous cycle
        (``t``: this cycle's time, s; None: no slew).
        Returns the estimate for the plan's ``info`` (None without an estimator)."""
        est = self.estimator
        if est is None:
            return None
        e = est.estimate
        if self._auto_t_a:
            target = float(e.t_a if e.prior else e.t_a_bound if e.changing
                           else min(e.t_a_bound, e.t_a + SHIFT_SPREAD_S))
            # an estimator the watch started keeps the limits on the told t_a until its
            # first valid window: the prior range's end would slow the car in mid-corner
            limits = (None if e.prior and self._make_estimator is not None
                      else float(e.t_a_bound))
            if e.prior and getattr(est, "signal", None) == "yaw":
                # the yaw path's warm-up: the limits on the prior's point, not the range's
                # end (the cautious brake from a flying start took the rear's grip and spun
                # the car over-shifted); the car holds its speed instead (:meth:`warming_up`)
                limits = float(e.t_a)
            if (t is not None and self._t_applied is not None
                    and getattr(est, "signal", None) == "yaw"):
                dt = max(float(t) - self._t_applied, 0.0)
                step = YAW_SHIFT_SLEW * dt
                now = float(self.compensation.t_a)
                target = min(max(target, now - step), now + step)
                if limits is not None and self._bound_t_a is not None:
                    limits = max(limits, self._bound_t_a - YAW_LIMITS_SLEW * dt)
            if t is not None:
                self._t_applied = float(t)
            self.compensation.t_a = target
            self._bound_t_a = limits
        if self._auto_K:
            K = snap_steering_lag(float(e.K_delta), self.steering_lag())
            if K != self.steering_lag():
                self.set_steering_lag(K)
        return e.as_dict() | {"t_a_used_s": self.compensation.t_a,
                              "t_a_limits_s": self.bound_t_a(),
                              "K_delta_used_1ps": self.steering_lag()}

    def warming_up(self) -> bool:
        """Whether the yaw-rate path (an estimator with ``signal`` ``yaw`` estimating t_a)
        is still on its prior: no fit confirmed yet. A controller holds its speed then (Plan
        A: the speed reference at most the measured speed): accelerating on a delay the data
        have not shown builds the swing the first fit comes too late for, braking hard takes
        the rear's grip (``docs/tuning.md``, "Online actuation estimation")."""
        est = self.estimator
        return (est is not None and self._auto_t_a and getattr(est, "signal", None) == "yaw"
                and bool(est.estimate.prior))

    def bound_t_a(self) -> float:
        """Actuation delay (s) the delay-dependent limits assume this cycle (Plan A's caution
        blend, reaction-time speed scaling and tube gain share): the t_a in use, or with t_a
        estimated online the estimator's upper bound — before its first valid window the
        upper end of the prior's range, so the car drives as cautiously as the largest delay
        it may have requires until the data say otherwise (on the yaw-rate path: the prior's
        point, the car holding its speed, :meth:`warming_up`; a new bound's fall is
        slewed, :data:`YAW_LIMITS_SLEW`)."""
        t_a = float(self.compensation.t_a)
        if self._auto_t_a and self._bound_t_a is not None:
            return max(t_a, self._bound_t_a)
        return t_a
