"""Compiled per-cycle numerics (optional extra ``fast``: numba).

The controller model's numba forms are compiled from the one declaration
(:mod:`dartmpc.control.model.declaration`): its right-hand side (:func:`model_f`) and the
linearisation generated from it (:mod:`dartmpc.control.model._linearisation`), instantiated
on numba's scalar operations. :func:`augmented_entries` writes ``h ·`` the generated entries of
the ZOH augmented matrices ``[[A, B, r], [0, 0, 0]] h`` of
:func:`dartmpc.control.model.dynamics.discretize_batch` in one compiled loop over the horizon
(one call of a few µs instead of the numpy path's ~60 numpy calls on 30-element arrays);
:func:`zoh_exponential` then takes the exponential of those matrices (Taylor polynomial and
squarings, on the 7 rows that are not the identity's, skipping zeros: about half the time of
numpy's batched 10 x 10 products).
Without numba, ``dynamics`` evaluates the same generated code on numpy arrays; the two agree
to roundoff (tested).

The packed parameters ``pv`` (float64) are built by ``dynamics._kernel_params`` in the order
of :data:`dartmpc.control.model.declaration.PACKED`.

:func:`rollout_steps` is ``dynamics.rollout``'s RK4 loop, with the reference curvature either
given per step or evaluated from the reference's spline tables (:func:`spline_curvature`,
``Track.curvature``'s arithmetic) at every sub-step: one call instead of four Python model
evaluations per sub-step.

numba's cache of a function checks only that function's own source file, and these kernels
compile the declaration's functions into themselves: :func:`_drop_stale_cache` removes this
module's cached machine code when a source they compile in (the declaration, the generated
linearisation, the angle wrap, the axle's friction room) changes.

:func:`traction_bounds` is Plan A's traction limits on the pedal
(``PlanAProblem.traction_limits``): every axle's room of
:func:`dartmpc.vehicle.traction.axle_room_scalar` at every step in one call, instead of ~25
numpy calls on 30-element arrays per axle.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from numba import njit

from dartmpc import angles
from dartmpc.angles import wrap_scalar
from dartmpc.control.model import _linearisation, declaration
from dartmpc.track.kernels import cubic_derivatives
from dartmpc.vehicle import traction


def _drop_stale_cache() -> None:
    """Delete this module's numba cache files when a source compiled into them changed
    (SHA-256 of those sources kept next to the cache); a no-op where that folder is not
    writable."""
    deps = hashlib.sha256(b"".join(Path(m.__file__).read_bytes()
                                   for m in (declaration, _linearisation, angles, traction))
                          ).hexdigest()
    cache = Path(__file__).with_name("__pycache__")
    stamp = cache / "kernels.deps"
    try:
        if stamp.is_file() and stamp.read_text() == deps:
            return
        for old in cache.glob("kernels.*.nb[ic]"):
            old.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(deps)
    except OSError:
        pass


_drop_stale_cache()
_wrap = njit(cache=True)(wrap_scalar)
# the declaration's primitives and right-hand side compiled from their one source
_NB = declaration.backend({**declaration.SCALAR_OPS,
                           "where": njit(cache=True)(declaration.SCALAR_OPS["where"])},
                          "numba", wrap=njit(cache=True))
_rhs = _NB["rhs"]
_substeps = njit(cache=True)(declaration.rk4_substeps)
# ... and its generated linearisation: values and their (row, column) in [[A, B, r]]
_lin_linear, _lin_saturating, _lin_combined = (
    njit(cache=True)(declaration.instantiate(getattr(_linearisation, name), _NB, "numba"))
    for name in ("linear", "saturating", "combined"))
_POS_LINEAR, _POS_SATURATING, _POS_COMBINED = (
    np.array(_linearisation.ENTRIES[name][:-2], dtype=np.int64)
    for name in ("linear", "saturating", "combined"))

_E1, _E2, _VX, _S = (declaration.STATES.E1, declaration.STATES.E2, declaration.STATES.VX,
                      declaration.STATES.S)
_NX = len(declaration.STATES)


@njit(cache=True)
def _write(Mk: np.ndarray, vals: tuple, pos: np.ndarray, h: float) -> tuple[float, float]:
    """``Mk[pos[i]] = h vals[i]``; returns the last two values (the axle forces)."""
    for i in range(pos.shape[0]):
        Mk[pos[i, 0], pos[i, 1]] = h * vals[i]
    return vals[-2], vals[-1]


@njit(cache=True)
def augmented_entries(X: np.ndarray, U: np.ndarray, kap: np.ndarray, pv: np.ndarray,
                      saturating: bool, combined: bool, h: float, M: np.ndarray,
                      forces: np.ndarray) -> None:
    """Write ``h ·`` the generated entries of ``[[A, B, r], [0, 0, 0]]`` at each
    ``(X[k], U[k], kap[k])`` into ``M`` (n, 10, 10), zero elsewhere on entry; ``forces``
    (2, n) receives the lateral axle forces ``F_f``, ``F_r`` (N)."""
    for k in range(U.shape[0]):
        if combined:
            Ff, Fr = _write(M[k], _lin_combined(X[k], U[k], kap[k], pv), _POS_COMBINED, h)
        elif saturating:
            Ff, Fr = _write(M[k], _lin_saturating(X[k], U[k], kap[k], pv), _POS_SATURATING, h)
        else:
            Ff, Fr = _write(M[k], _lin_linear(X[k], U[k], kap[k], pv), _POS_LINEAR, h)
        forces[0, k], forces[1, k] = Ff, Fr


# --- Plan A's traction limits (plan_a_problem.PlanAProblem.traction_limits) ------------------
_axle_room = njit(cache=True)(traction.axle_room_scalar)


@njit(cache=True)
def traction_bounds(Ff: np.ndarray, Fr: np.ndarray, axles: np.ndarray, K_p: float,
                    lo: np.ndarray, hi: np.ndarray) -> None:
    """``hi[k]`` = the smallest drive room, ``lo[k]`` = minus the smallest brake room of the
    axle rows ``axles`` (m, 6: lateral force 0 = ``Ff`` / 1 = ``Fr`` (N), bound +1 = drive /
    -1 = brake, the quadratic's ``A``, ``B``, ``peak²`` and ``slope`` of
    :func:`dartmpc.vehicle.traction.axle_quadratic`) at step k, both divided by ``K_p``
    (m/s² per model pedal): ``∓inf / K_p`` without a row of that kind. The rows are taken in
    order and NaN propagates, as ``np.minimum`` / ``np.maximum`` in the numpy path."""
    for k in range(Ff.shape[0]):
        h = math.inf
        low = -math.inf
        for j in range(axles.shape[0]):
            F = Ff[k] if axles[j, 0] == 0.0 else Fr[k]
            r = _axle_room(F, axles[j, 2], axles[j, 3], axles[j, 4], axles[j, 5])
            if axles[j, 1] > 0.0:
                h = h if (h <= r or h != h) else r
            else:
                r = -r
                low = low if (low >= r or low != low) else r
        lo[k] = low / K_p
        hi[k] = h / K_p


# --- the nonlinear model and its RK4 rollout (model._f_scalar / model.rollout) ------------------


@njit(cache=True)
def spline_curvature(s: float, dseg: np.ndarray, hs: float, length: float, closed: bool
                     ) -> float:
    """κ(s) (1/m) of a reference Track at an unwrapped ``s`` (m): ``Track.wrap`` then
    ``UniformCubic.curvature`` on the derivative table ``dseg`` (n, 4, 2) with knot step
    ``hs`` (m) and period / end ``length`` (m)."""
    if closed:
        r = np.mod(s, length)
        s = 0.0 if r >= length else r
        s = np.mod(s, length)
    else:
        s = min(max(s, 0.0), length)
    d1x, d1y, d2x, d2y = cubic_derivatives(dseg, hs, s)
    return (d1x * d2y - d1y * d2x) / math.pow(math.sqrt(d1x * d1x + d1y * d1y), 3.0)


@njit(cache=True)
def model_f(x: np.ndarray, d: float, ped: float, kp: float, pv: np.ndarray, saturating: bool,
            combined: bool, out: np.ndarray) -> None:
    """``out`` = dx/dt of the controller model at state ``x`` (7,), steering command ``d``
    (rad), model pedal ``ped`` and curvature ``kp`` (1/m): the declaration's right-hand side
    (:func:`dartmpc.control.model.declaration.rhs`, compiled from the same source)."""
    dx, _ = _rhs(x, (d, ped), kp, pv, saturating, combined)
    for i in range(_NX):
        out[i] = dx[i]


@njit(cache=True)
def rollout_steps(x0: np.ndarray, U: np.ndarray, steps: np.ndarray, max_step: float,
                  kap: np.ndarray, dseg: np.ndarray, hs: float, length: float, closed: bool,
                  pv: np.ndarray, saturating: bool, combined: bool, X: np.ndarray) -> None:
    """RK4 rollout of ``model.rollout``: ``X[k + 1]`` after step ``k`` of ``steps[k]`` seconds
    under ``U[k]``, each split into ``ceil(steps[k] / max_step)`` sub-steps. The curvature of
    a sub-step is ``kap[min(k, len - 1)]`` when ``kap`` is not empty, else the spline's at the
    sub-step's start (:func:`spline_curvature`)."""
    n = steps.shape[0]
    x = x0.copy()
    X[0] = x
    k1, k2, k3, k4 = np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(_NX)
    xt = np.empty(_NX)
    for k in range(n):
        d, ped = U[k, 0], U[k, 1]
        m_sub = _substeps(steps[k], max_step, x[_VX], ped, pv)
        h = steps[k] / m_sub
        hh = 0.5 * h
        h6 = h / 6.0
        for _ in range(m_sub):
            if kap.shape[0] > 0:
                kp = kap[min(k, kap.shape[0] - 1)]
            else:
                kp = spline_curvature(x[_S], dseg, hs, length, closed)
            model_f(x, d, ped, kp, pv, saturating, combined, k1)
            for i in range(_NX):
                xt[i] = x[i] + hh * k1[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, k2)
            for i in range(_NX):
                xt[i] = x[i] + hh * k2[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, k3)
            for i in range(_NX):
                xt[i] = x[i] + h * k3[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, k4)
            for i in range(_NX):
                x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        X[k + 1] = x


# --- the delay shift's replay of the low-level law (compensation.DelayCompensation.predict) ----
#: kinds of a replayed tick (dartmpc.runtime.law: no plan, plan run out, plan without / with
#: tube feedback on the error in flight, with feedback on the predicted state)
NO_PLAN, UNDERRUN, OPEN, FLIGHT, PREDICTED = 0, 1, 2, 3, 4
#: columns of :func:`replay_inputs`' plan table (one row per buffered plan, oldest first)
(PLAN_T_START, PLAN_ARRIVAL, PLAN_DT, PLAN_N, PLAN_STALE, PLAN_X_ROW, PLAN_X_ROWS, PLAN_K_ROW,
 PLAN_U_ROW, PLAN_RANGE_ROW) = range(10)


@njit(cache=True, inline="always")
def _plan_in_force(plans: np.ndarray, tau: float, time_eps: float) -> tuple[int, int, float]:
    """``runtime.buffer.PlanBuffer.lookup``'s selection and step arithmetic on a plan table
    (columns ``PLAN_*``): the row ``j`` of the newest plan arrived and started by ``tau``, its
    step ``k`` and the fraction into it (clipped to [0, 1] as Python's ``min(max(…))``), or
    ``(-1, 0, 0.0)`` when no plan is in force."""
    j = plans.shape[0] - 1
    while j >= 0:
        if plans[j, PLAN_T_START] <= tau + time_eps and plans[j, PLAN_ARRIVAL] <= tau + time_eps:
            break
        j -= 1
    if j < 0:
        return -1, 0, 0.0
    dt = plans[j, PLAN_DT]
    q = (tau - plans[j, PLAN_T_START]) / dt
    k = math.floor(q + time_eps / dt)
    if k < 0:
        k = 0
    frac = q - k
    frac = 0.0 if 0.0 > frac else frac
    frac = 1.0 if 1.0 < frac else frac
    return j, k, frac


@njit(cache=True)
def replay_inputs(t: float, h: float, lag: float, flight: bool, time_eps: float,
                  plans: np.ndarray, U: np.ndarray, X: np.ndarray, Ks: np.ndarray,
                  R: np.ndarray, kind: np.ndarray, ubar: np.ndarray, K: np.ndarray,
                  xbar: np.ndarray, prange: np.ndarray) -> None:
    """:func:`replay_steps`' per-tick inputs (``kind`` … ``prange``, n ticks, every entry
    written) for the ticks ``τ = t + i h − lag``: the plan in force at each as
    ``runtime.buffer.PlanBuffer.lookup`` selects it (the newest plan arrived and started by
    τ, the same step index and fraction arithmetic), its command, gain, pedal bounds and
    nominal state ``runtime.buffer.nominal_state`` — ``DelayCompensation._replay_inputs``'
    loop in one call. ``plans`` (m, 10): one row per buffered plan, oldest first (columns
    ``PLAN_*``: t_start, arrival, dt, commands n, stale (0/1), first row of its nominal in
    ``X`` and its row count, its gain in ``Ks`` (−1: no tube feedback), first row of its
    commands in ``U`` and of its pedal bounds in ``R`` (−1: none)); ``flight``: the error of
    the commands in flight is known."""
    nx = xbar.shape[1]
    for i in range(kind.shape[0]):
        kind[i] = NO_PLAN
        ubar[i, 0] = 0.0
        ubar[i, 1] = 0.0
        for r in range(K.shape[1]):
            for c in range(K.shape[2]):
                K[i, r, c] = 0.0
        for c in range(nx):
            xbar[i, c] = 0.0
        prange[i, 0] = -math.inf
        prange[i, 1] = math.inf
        tau = t + i * h - lag
        j, k, frac = _plan_in_force(plans, tau, time_eps)
        if j < 0:
            continue
        if k >= int(plans[j, PLAN_N]) or plans[j, PLAN_STALE] != 0.0:
            kind[i] = UNDERRUN
            continue
        u0 = int(plans[j, PLAN_U_ROW]) + k
        ubar[i, 0] = U[u0, 0]
        ubar[i, 1] = U[u0, 1]
        kr = int(plans[j, PLAN_K_ROW])
        if kr < 0:
            kind[i] = OPEN
            continue
        rr = int(plans[j, PLAN_RANGE_ROW])
        if rr >= 0:
            prange[i, 0] = R[rr + k, 0]
            prange[i, 1] = R[rr + k, 1]
        for r in range(K.shape[1]):
            for c in range(K.shape[2]):
                K[i, r, c] = Ks[kr, r, c]
        if tau < t - time_eps:
            kind[i] = FLIGHT if flight else OPEN
            continue
        kind[i] = PREDICTED
        x0, rows = int(plans[j, PLAN_X_ROW]), int(plans[j, PLAN_X_ROWS])
        if k + 1 >= rows:
            for c in range(nx):
                xbar[i, c] = X[x0 + rows - 1, c]
        elif frac == 0.0:
            for c in range(nx):
                xbar[i, c] = X[x0 + k, c]
        else:
            for c in range(nx):
                a = X[x0 + k, c]
                xbar[i, c] = a + frac * (X[x0 + k + 1, c] - a)



@njit(cache=True)
def replay_steps(x0: np.ndarray, t: float, h: float, d: float, lag: float, kind: np.ndarray,
                 ubar: np.ndarray, K: np.ndarray, xbar: np.ndarray, prange: np.ndarray,
                 e_flight: np.ndarray, hold: float, delta_max: float, brake: float, gains: np.ndarray,
                 s_period: float, time_eps: float, dseg: np.ndarray, hs: float,
                 length: float, closed: bool, pv: np.ndarray, saturating: bool,
                 combined: bool, X: np.ndarray) -> None:
    """``X[i + 1]``: the controller state after replaying tick ``i`` of the low-level law
    (``runtime.law.issue``) from ``x0`` at ``t``: tick ``i`` issues at ``τ = t + i h − lag``
    and acts for ``min(h, d − i h)`` seconds (one RK4 step, curvature from the spline at its
    start). Per tick the caller looked up the plan in force (``kind``, ``ubar`` (n, 2),
    ``K`` (n, 2, 7), ``xbar`` (n, 7) = x̄(τ), ``prange`` (n, 2) the plan's bounds on the
    pedal the feedback moves it to, ``∓inf`` for none); ``e_flight`` the measured error of the
    commands in flight; the predicted error is ``x(τ) − x̄(τ)`` with x(τ) interpolated in
    ``X`` and ``s`` wrapped to ±``s_period``/2 (``s_period`` ≤ 0: open)."""
    n = kind.shape[0]
    X[0] = x0
    x = x0.copy()
    e = np.empty(_NX)
    k1, k2, k3, k4, xt = np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(_NX)
    for i in range(n):
        kd = kind[i]
        if kd == 0:
            dl, p = hold, 0.0
        elif kd == 1:
            dl, p = hold, brake
        else:
            dl, p = ubar[i, 0], ubar[i, 1]
            if kd >= 3:
                if kd == 3:
                    for c in range(_NX):
                        e[c] = e_flight[c]
                else:
                    tau = t + i * h - lag
                    q = (tau - t) / h
                    j = min(math.floor(q + time_eps / h), i)
                    for c in range(_NX):
                        xq = X[j, c] if j + 1 >= i + 1 else X[j, c] + (q - j) * (X[j + 1, c]
                                                                                 - X[j, c])
                        e[c] = xq - xbar[i, c]
                    if s_period > 0.0:
                        e[_S] = (e[_S] + 0.5 * s_period) % s_period - 0.5 * s_period
                fb0 = 0.0
                fb1 = 0.0
                for c in range(_NX):
                    fb0 += K[i, 0, c] * e[c]
                    fb1 += K[i, 1, c] * e[c]
                pb = p
                dl, p = dl + fb0, p + fb1
                p = min(max(p, min(prange[i, 0], pb)), max(prange[i, 1], pb))
        dl = min(max(dl, -delta_max), delta_max)
        p = min(max(p, -1.0), 1.0)
        if not (math.isfinite(dl) and math.isfinite(p)):
            dl, p = hold, brake
        hold = dl
        p *= gains[0] if p >= 0 else gains[1]
        span = min(h, d - i * h)
        m_sub = _substeps(span, span, x[_VX], p, pv)   # one RK4 step unless stiff
        dur = span / m_sub
        for _ in range(m_sub):
            kp = spline_curvature(x[_S], dseg, hs, length, closed)
            model_f(x, dl, p, kp, pv, saturating, combined, k1)
            for c in range(_NX):
                xt[c] = x[c] + 0.5 * dur * k1[c]
            model_f(xt, dl, p, kp, pv, saturating, combined, k2)
            for c in range(_NX):
                xt[c] = x[c] + 0.5 * dur * k2[c]
            model_f(xt, dl, p, kp, pv, saturating, combined, k3)
            for c in range(_NX):
                xt[c] = x[c] + dur * k3[c]
            model_f(xt, dl, p, kp, pv, saturating, combined, k4)
            for c in range(_NX):
                x[c] = x[c] + dur / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
        X[i + 1] = x


@njit(cache=True)
def _plan_error(tau: float, x: np.ndarray, plans: np.ndarray, X: np.ndarray, s_period: float,
                time_eps: float, e: np.ndarray) -> bool:
    """``DelayCompensation._error``: ``e = x − x̄(τ)`` of the plan in force at ``tau``
    (``PlanBuffer.lookup``'s selection and step arithmetic, ``nominal_state``; ``s`` wrapped
    to ±``s_period``/2 when ``s_period`` > 0) and True, or False (``e`` untouched) when no plan
    is in force or it has no tube feedback."""
    j, k, frac = _plan_in_force(plans, tau, time_eps)
    if j < 0 or plans[j, PLAN_K_ROW] < 0:
        return False
    x0, rows = int(plans[j, PLAN_X_ROW]), int(plans[j, PLAN_X_ROWS])
    for c in range(_NX):
        if k + 1 >= rows:
            xb = X[x0 + rows - 1, c]
        elif frac == 0.0:
            xb = X[x0 + k, c]
        else:
            a = X[x0 + k, c]
            xb = a + frac * (X[x0 + k + 1, c] - a)
        e[c] = x[c] - xb
    if s_period > 0.0:
        e[_S] = (e[_S] + 0.5 * s_period) % s_period - 0.5 * s_period
    return True


@njit(cache=True)
def shift_predictions(t: float, x0: np.ndarray, d1: float, d2: float, lag: float, h: float,
                      plans: np.ndarray, U: np.ndarray, Xp: np.ndarray, Ks: np.ndarray,
                      R: np.ndarray, hold: float, delta_max: float, brake: float,
                      gains: np.ndarray, s_period: float, time_eps: float, dseg: np.ndarray,
                      hs: float, length: float, closed: bool, pv: np.ndarray,
                      saturating: bool, combined: bool, out: np.ndarray) -> None:
    """``DelayCompensation.shift``'s two predictions in ``full`` mode in one call:
    ``out[0]`` = x̂(t + d1) from ``x0`` at ``t``, ``out[1]`` = x̂(t + d1 + d2) from ``out[0]``
    at ``t + d1``, each as ``DelayCompensation.predict`` with the lag ``lag`` (a prediction
    over ``d`` ≤ 0 keeps its start): the in-flight error (:func:`_plan_error`), the per-tick
    look-ups (:func:`replay_inputs`) and the replay (:func:`replay_steps`) on the buffer's
    packed plans (``runtime.buffer.PlanTable``) — the same calls on the same numbers."""
    xs = x0.copy()
    e = np.empty(_NX)
    zero = np.zeros(_NX)
    for stage in range(2):
        tt = t if stage == 0 else t + d1
        d = d1 if stage == 0 else d2
        if d > 0.0:
            n = max(1, math.ceil(d / h - 1e-9))
            flight = _plan_error(tt, xs, plans, Xp, s_period, time_eps, e)
            kind = np.empty(n, dtype=np.int64)
            ubar = np.empty((n, 2))
            K = np.empty((n, 2, _NX))
            xbar = np.empty((n, _NX))
            prange = np.empty((n, 2))
            replay_inputs(tt, h, lag, flight, time_eps, plans, U, Xp, Ks, R, kind, ubar, K,
                          xbar, prange)
            Xo = np.empty((n + 1, _NX))
            replay_steps(xs, tt, h, d, lag, kind, ubar, K, xbar, prange,
                         e if flight else zero, hold, delta_max, brake, gains, s_period,
                         time_eps, dseg, hs, length, closed, pv, saturating, combined, Xo)
            xs = Xo[n].copy()
        for c in range(_NX):
            out[stage, c] = xs[c]


# --- Plan B's policy rollout (guard.policy_rollout) with a compiled MLP policy ---------------
@njit(cache=True)
def _spline_point(s: float, seg: np.ndarray, dseg: np.ndarray, hs: float, length: float,
                  closed: bool) -> tuple[float, float, float, float]:
    """``(x, y, x', y')`` of ``UniformCubic.eval(s, 1)`` (``s`` as ``_locate`` takes it)."""
    if closed:
        s = np.mod(s, length)
    n = seg.shape[0]
    k = min(max(math.floor(s / hs), 0), n - 1)
    u = s - k * hs
    px = ((seg[k, 0, 0] * u + seg[k, 1, 0]) * u + seg[k, 2, 0]) * u + seg[k, 3, 0]
    py = ((seg[k, 0, 1] * u + seg[k, 1, 1]) * u + seg[k, 2, 1]) * u + seg[k, 3, 1]
    dx = (dseg[k, 0, 0] * u + dseg[k, 1, 0]) * u + dseg[k, 2, 0]
    dy = (dseg[k, 0, 1] * u + dseg[k, 1, 1]) * u + dseg[k, 2, 1]
    return px, py, dx, dy


@njit(cache=True)
def _track_wrap(s: float, length: float, closed: bool) -> float:
    """``Track.wrap`` of one arc length."""
    if not closed:
        return min(max(s, 0.0), length)
    r = np.mod(s, length)
    return 0.0 if r >= length else r


@njit(cache=True)
def mlp_forward(xi: np.ndarray, dims: np.ndarray, wflat: np.ndarray, mean: np.ndarray,
                std: np.ndarray, spread: np.ndarray, centre: np.ndarray, out: np.ndarray) -> None:
    """``centre + spread · tanh(W_L … tanh(W_1 (xi − mean) / std + b_1) … + b_L)`` in float32
    (the ONNX graph ``policy.OnnxPolicy.mlp`` recognises: Sub, Div, (Gemm, Tanh)+, Mul, Add).
    ``wflat`` holds per layer ``W`` (n_out, n_in) row-major then ``b``; ``dims`` the widths
    ``[n_0, …, n_L]``; ``xi`` (n_0,) float32, ``out`` (n_L,) float64."""
    width = 0
    for i in range(dims.shape[0]):
        width = max(width, dims[i])
    h = np.empty(width, dtype=np.float32)
    g = np.empty(width, dtype=np.float32)
    for i in range(dims[0]):
        h[i] = (xi[i] - mean[i]) / std[i]
    off = 0
    for layer in range(dims.shape[0] - 1):
        n_in, n_out = dims[layer], dims[layer + 1]
        b0 = off + n_in * n_out
        for o in range(n_out):
            acc = wflat[b0 + o]
            for i in range(n_in):
                acc += wflat[off + o * n_in + i] * h[i]
            g[o] = np.tanh(acc)
        for o in range(n_out):
            h[o] = g[o]
        off = b0 + n_out
    for o in range(dims[dims.shape[0] - 1]):
        out[o] = float(centre[o] + spread[o] * h[o])


@njit(cache=True)
def policy_rollout_mlp(x0: np.ndarray, dt: float, max_step: float, seg: np.ndarray,
                       dseg: np.ndarray, hs: float, length: float, closed: bool,
                       s_knots: np.ndarray, v_knots: np.ndarray, lookahead_time: float,
                       min_lookahead: float, dims: np.ndarray, wflat: np.ndarray,
                       mean: np.ndarray, std: np.ndarray, spread: np.ndarray,
                       centre: np.ndarray, lim: np.ndarray, gains: np.ndarray, pv: np.ndarray,
                       saturating: bool, combined: bool, X: np.ndarray, U: np.ndarray) -> bool:
    """``guard.policy_rollout_stepwise`` in one call: per step the features of
    ``policy.features`` (the reference's spline tables ``seg`` / ``dseg``, its speed profile
    ``np.interp`` on ``s_knots`` / ``v_knots``), the MLP (:func:`mlp_forward`), the command
    clipped to ``±lim`` and one RK4 step of :func:`rollout_steps` (curvature from the spline)
    on the model's pedal (the car's times ``gains`` = (drive, brake), the
    :class:`~dartmpc.control.model.pedal.PedalMap`). Fills ``X`` (N+1, 7), ``U`` (N, 2, the
    car's pedal); False when features leave float32's range, the policy's
    output is not finite or the state diverges (the stepwise rollout's None)."""
    N = U.shape[0]
    for i in range(_NX):
        if not math.isfinite(x0[i]):
            return False   # (a NaN arc length would index the spline tables out of bounds)
    X[0] = x0
    xi = np.empty(5, dtype=np.float32)
    u = np.empty(2)
    steps = np.full(1, dt)
    no_kap = np.empty(0)
    Xs = np.empty((2, _NX))
    um = np.empty((1, 2))
    for k in range(N):
        s = _track_wrap(X[k, _S], length, closed)
        e1, e2, v = X[k, _E1], X[k, _E2], X[k, _VX]
        px, py, dx, dy = _spline_point(s, seg, dseg, hs, length, closed)
        nrm = math.sqrt(dx * dx + dy * dy)
        ex, ey = px + e1 * (-(dy / nrm)), py + e1 * (dx / nrm)
        psi = math.atan2(dy, dx) + e2
        s_wp = _track_wrap(s + max(min_lookahead, lookahead_time * v), length, closed)
        wx, wy, wdx, wdy = _spline_point(s_wp, seg, dseg, hs, length, closed)
        ddx, ddy = wx - ex, wy - ey
        c, sn = math.cos(psi), math.sin(psi)
        dth = _wrap(math.atan2(wdy, wdx) - psi)
        s_q = np.mod(s_wp, length) if closed else s_wp
        feats = (c * ddx + sn * ddy, -sn * ddx + c * ddy, dth, v, np.interp(s_q, s_knots,
                                                                              v_knots))
        for i in range(5):
            if not abs(feats[i]) < 1e30:
                return False
            xi[i] = feats[i]
        mlp_forward(xi, dims, wflat, mean, std, spread, centre, u)
        for j in range(2):
            if not math.isfinite(u[j]):
                return False
            U[k, j] = min(max(u[j], -lim[j]), lim[j])
        um[0, 0] = U[k, 0]
        um[0, 1] = U[k, 1] * (gains[0] if U[k, 1] >= 0 else gains[1])
        rollout_steps(X[k], um, steps, max_step, no_kap, dseg, hs, length, closed, pv,
                      saturating, combined, Xs)
        for i in range(_NX):
            if not math.isfinite(Xs[1, i]):
                return False
            X[k + 1, i] = Xs[1, i]
    return True



@njit(cache=True, inline="always")
def _top_product(L: np.ndarray, G: np.ndarray, diag: float, tail: float, T: np.ndarray) -> None:
    """``T = diag [I 0] + L[:, :7] G + tail [0 L[:, 7:]]``: the first 7 rows of ``L̃ G̃`` for
    10 x 10 ``L̃ = [L; 0]``, ``G̃ = [G; 0 g I]`` with ``tail = g`` (plus ``diag`` I), skipping
    the zeros of ``L``."""
    a = T.shape[1]
    for i in range(_NX):
        for j in range(a):
            T[i, j] = 0.0
        T[i, i] = diag
        for k in range(_NX):
            m = L[i, k]
            if m != 0.0:
                for j in range(a):
                    T[i, j] += m * G[k, j]
        for k in range(_NX, a):
            T[i, k] += tail * L[i, k]


@njit(cache=True)
def zoh_exponential(M: np.ndarray, order: int, squarings: int, out: np.ndarray) -> None:
    """``exp(M_k)`` of the augmented matrices ``M`` (n, 10, 10), whose rows 7-9 are zero, by
    the Taylor polynomial of degree ``order`` in Horner form (scaled by ``order!``) and
    ``squarings`` squarings: ``model.discretize_batch``'s arithmetic on the first 7 rows only
    (the others are those of the identity), skipping the zeros of ``M``. ``out`` (n, 7, 10)."""
    n, a = M.shape[0], M.shape[1]
    G = np.empty((_NX, a))
    T = np.empty((_NX, a))
    for k in range(n):
        Mk = M[k]
        # G_q = q I + M, G_j = (q!/(j-1)!) I + M G_{j+1}; the last rows of G_j are g I
        gamma = float(order)
        for i in range(_NX):
            for j in range(a):
                G[i, j] = Mk[i, j]
            G[i, i] += gamma
        for jj in range(order - 1, 0, -1):
            _top_product(Mk, G, gamma * jj, gamma, T)
            gamma *= jj
            G, T = T, G
        inv = 1.0 / gamma
        for i in range(_NX):
            for j in range(a):
                G[i, j] *= inv
        for _ in range(squarings):   # E <- E E, the last rows of E being [0 I]
            _top_product(G, G, 0.0, 1.0, T)
            G, T = T, G
        out[k] = G


# --- Plan A's QP data (qp.tube_mpc.TubeMPC.solve) -------------------------------------------
_HUGE = 1e20   # tube_mpc._HUGE: beyond it a datum is a diverged state
#: flags of :func:`qp_vectors`: data not finite / beyond _HUGE (Ax, q, the bounds), empty
#: bounds, left-out dynamics entries nonzero and finite (A, B: a caller's error), not finite
QP_AX, QP_Q, QP_BOUNDS, QP_EMPTY, QP_OUT_A, QP_OUT_B, QP_OUT_NONFINITE = 1, 2, 4, 8, 16, 32, 64


@njit(cache=True, inline="always")
def _huge(v: float) -> bool:
    return not abs(v) < _HUGE       # NaN too


@njit(cache=True)
def _left_out(flat: np.ndarray, idx: np.ndarray) -> tuple[bool, bool]:
    """(any entry at ``idx`` nonzero (NaN counts), all of them finite)."""
    nonzero, finite = False, True
    for t in range(idx.shape[0]):
        w = flat[idx[t]]
        if w != 0.0:
            nonzero = True
        if not math.isfinite(w):
            finite = False
    return nonzero, finite


@njit(cache=True)
def qp_vectors(x_init: np.ndarray, A: np.ndarray, B: np.ndarray, c: np.ndarray,
               x_ref: np.ndarray, u_lb: np.ndarray, u_ub: np.ndarray, u_prev: np.ndarray,
               du_max: np.ndarray, lag: np.ndarray, e1_left: np.ndarray, e1_right: np.ndarray,
               cbf_left: np.ndarray, cbf_right: np.ndarray, box_lb: np.ndarray,
               box_ub: np.ndarray, extra_A: np.ndarray, extra_b: np.ndarray, qN: np.ndarray,
               rel: bool, s0: float, s_box: int, keep_A: np.ndarray, keep_B: np.ndarray,
               out_A: np.ndarray, out_B: np.ndarray, extra_cols: np.ndarray,
               layout: np.ndarray, Q2: np.ndarray, Rd2: np.ndarray, vals: np.ndarray,
               perm: np.ndarray, Ax: np.ndarray, q: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> int:
    """``TubeMPC.solve``'s data of one cycle in one call: the QP data (``QPData``'s arrays,
    C-contiguous; ``extra_A`` / ``extra_b`` of shape (0, 0, 7) / (0, 0) for none) posed
    relative to the start when ``rel`` (``s ← s − s0``, ``TubeMPC._relative_to_start``'s
    arithmetic; ``s_box`` the box column of s or −1), written into the constraint values
    ``Ax`` (through ``vals``, the COO values whose first ``layout[11]`` are the constant
    ones, and ``perm``), ``q`` and the bounds ``lo`` / ``hi`` (both holding the templates on
    entry) as ``TubeMPC._assemble`` writes them; ``qN`` is ``q``'s terminal part, computed by
    the caller. ``layout``: the variable offsets ``ox``, ``ou`` and the first rows of the
    dynamics, initial-condition, input, rate, steering-lag, box, e1, CBF and extra blocks.
    Returns the ``QP_*`` flags of the checks ``TubeMPC.solve`` makes before OSQP (0: none)."""
    N, nx = A.shape[0], A.shape[1]
    nu, nb = B.shape[2], box_lb.shape[1]
    S = _S
    ox, ou, r_dyn, r_init, r_u, r_rate = layout[0], layout[1], layout[2], layout[3], layout[4], layout[5]
    r_lag, r_box, r_e1, r_cbf, r_extra, o = (layout[6], layout[7], layout[8], layout[9],
                                            layout[10], layout[11])
    Af, Bf = A.reshape(-1), B.reshape(-1)
    for t in range(keep_A.shape[0]):
        vals[o + t] = -Af[keep_A[t]]
    o += keep_A.shape[0]
    for t in range(keep_B.shape[0]):
        vals[o + t] = -Bf[keep_B[t]]
    o += keep_B.shape[0]
    if extra_A.shape[0] > 0:
        M, ne = extra_A.shape[1], extra_cols.shape[0]
        for k in range(N):
            for j in range(M):
                for i in range(ne):
                    vals[o + (k * M + j) * ne + i] = extra_A[k, j, extra_cols[i]]
    else:
        for t in range(o, vals.shape[0]):
            vals[t] = 0.0
    flags = 0
    for t in range(perm.shape[0]):
        v = vals[perm[t]]
        Ax[t] = v
        if _huge(v):
            flags |= QP_AX
    for k in range(N):
        for i in range(nx):
            xr = x_ref[k, i] - s0 if (rel and i == S) else x_ref[k, i]
            q[ox + nx * k + i] = Q2[k, i] * xr
    for i in range(nx):
        q[ox + nx * N + i] = qN[i]
    for j in range(nu):
        q[ou + j] = Rd2[j] * u_prev[j]
    for k in range(N):
        for i in range(nx):
            ci = c[k, i]
            if rel:
                ci = ci + s0 * A[k, i, S]
                if i == S:
                    ci -= s0
            lo[r_dyn + nx * k + i] = ci
            hi[r_dyn + nx * k + i] = ci
    for i in range(nx):
        xi = 0.0 if (rel and i == S) else x_init[i]
        lo[r_init + i] = xi
        hi[r_init + i] = xi
    for k in range(N):
        for j in range(nu):
            lo[r_u + nu * k + j] = u_lb[k, j]
            hi[r_u + nu * k + j] = u_ub[k, j]
            lo[r_rate + nu * k + j] = -du_max[j]
            hi[r_rate + nu * k + j] = du_max[j]
        lo[r_lag + k] = -lag[k]
        hi[r_lag + k] = lag[k]
        for j in range(nb):
            bl, bu = box_lb[k, j], box_ub[k, j]
            if rel and j == s_box:
                bl -= s0
                bu -= s0
            lo[r_box + nb * k + j] = bl
            hi[r_box + nb * k + j] = bu
        hi[r_e1 + 2 * k] = e1_left[k]
        lo[r_e1 + 2 * k + 1] = -e1_right[k]
        hi[r_cbf + 2 * k] = cbf_left[k]
        lo[r_cbf + 2 * k + 1] = -cbf_right[k]
    for j in range(nu):
        lo[r_rate + j] += u_prev[j]
        hi[r_rate + j] += u_prev[j]
    if extra_b.shape[0] > 0:
        M = extra_b.shape[1]
        for k in range(N):
            for j in range(M):
                b = extra_b[k, j] - s0 * extra_A[k, j, S] if rel else extra_b[k, j]
                hi[r_extra + M * k + j] = b
    for t in range(q.shape[0]):
        if _huge(q[t]):
            flags |= QP_Q
    for t in range(lo.shape[0]):
        a, b = lo[t], hi[t]
        if (_huge(a) and abs(a) != math.inf) or (_huge(b) and abs(b) != math.inf):
            flags |= QP_BOUNDS
        if a == math.inf or b == -math.inf or a > b:
            flags |= QP_EMPTY
    nonzero, finite = _left_out(Af, out_A)
    if nonzero:
        flags |= QP_OUT_A if finite else QP_OUT_NONFINITE
    nonzero, finite = _left_out(Bf, out_B)
    if nonzero:
        flags |= QP_OUT_B if finite else QP_OUT_NONFINITE
    return flags
