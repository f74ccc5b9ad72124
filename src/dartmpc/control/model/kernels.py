"""Compiled per-cycle numerics (optional extra ``fast``: numba).

:func:`augmented_entries` fills the state-dependent entries of the ZOH augmented matrices
``[[A, B, r], [0, 0, 0]] h`` of :func:`dartmpc.control.model.dynamics.discretize_batch` in one compiled
loop over the horizon. It is the same arithmetic as the numpy path in ``model``
(``_augmented_numpy``: saturating magic-formula tyres with the floored tangent, combined-slip
scales with the faded pedal slopes, the closed-form affine residual), written per step
instead of per array: about 60 numpy calls on 30-element arrays (~110 µs per Plan A cycle)
become one call of a few µs. Without numba, ``model`` uses its numpy path; the two agree to
roundoff (tested).

The packed parameters ``pv`` (float64) are built by ``model._kernel_params``:
``[m, Iz, lf, lr, Cf, Cr, Fyf_max, Fyr_max, shape_f, shape_r, load_f, load_r, gain_drive_f,
gain_drive_r, gain_brake_f, gain_brake_r, K_p, K_f, K_delta]`` (tyre and combined-slip entries
unused when ``saturating`` / ``combined`` are False).

:func:`rollout_steps` is ``model.rollout``'s RK4 loop (the model of ``model._f_scalar`` in
:func:`model_f`), with the reference curvature either given per step or evaluated from the
reference's spline tables (:func:`spline_curvature`, ``Track.curvature``'s arithmetic) at every
sub-step: one call instead of four Python model evaluations per sub-step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dartmpc.angles import wrap_scalar

_wrap = njit(cache=True)(wrap_scalar)

# indices of StateIdx / InputIdx, inlined for the compiled loop
_E1, _DE1, _E2, _DE2, _VX, _S, _DELTA = range(7)
_NX = 7
_ONE = 9   # the augmented matrix's affine column


@njit(cache=True)
def _magic(alpha: float, C_alpha: float, D: float, shape: float, floor: float
           ) -> tuple[float, float]:
    B = C_alpha / (shape * D)
    ba = B * alpha
    theta = shape * math.atan(ba)
    return D * math.sin(theta), max(C_alpha * math.cos(theta) / (1.0 + ba * ba),
                                    floor * C_alpha)


@njit(cache=True)
def _scale(P: float, load: float, gain_drive: float, gain_brake: float, load_floor: float,
           ellipse_floor: float, kink_band: float) -> tuple[float, float]:
    rho_raw = 1.0 + load * P
    rho = max(rho_raw, load_floor)
    drho = load if rho_raw > load_floor else 0.0
    gain = gain_drive if P >= 0 else gain_brake
    X = gain * abs(P)
    lam2 = rho * rho - X * X
    floor2 = (ellipse_floor * rho) ** 2
    if lam2 > floor2:
        lam = math.sqrt(lam2)
        dlam = rho * drho - X * gain * np.sign(P)
    else:
        lam = math.sqrt(floor2)
        dlam = ellipse_floor**2 * rho * drho
    return lam, dlam * min(abs(P) / kink_band, 1.0) / lam


@njit(cache=True)
def augmented_entries(X: np.ndarray, U: np.ndarray, kap: np.ndarray, pv: np.ndarray,
                      saturating: bool, combined: bool, h: float, consts: np.ndarray,
                      M: np.ndarray, forces: np.ndarray) -> None:
    """Write ``h ·`` the state-dependent entries of ``M`` (n, 10, 10), whose constant entries
    the caller has set (unscaled), and scale the whole of ``M`` by ``h``; ``forces`` (2, n)
    receives the lateral axle forces ``F_f``, ``F_r`` (N). ``consts`` = ``[V_MIN,
    ONE_MINUS_KE_MIN, TANGENT_FLOOR, LOAD_FLOOR, ELLIPSE_FLOOR, KINK_BAND]``."""
    m, Iz, lf, lr, Cf, Cr = pv[0], pv[1], pv[2], pv[3], pv[4], pv[5]
    v_min, ke_min, tangent_floor = consts[0], consts[1], consts[2]
    n = U.shape[0]
    for k in range(n):
        e1, de1, e2, de2, vx, da = X[k, _E1], X[k, _DE1], X[k, _E2], X[k, _DE2], X[k, _VX], \
            X[k, _DELTA]
        kp = kap[k]
        fast = vx > v_min
        V = vx if fast else v_min
        iV = 1.0 / V
        af = da - (de1 + lf * de2) / V + e2 - lf * kp
        ar = -(de1 - lr * de2) / V + e2 + lr * kp
        Mk = M[k]
        if saturating:
            Ff, ctf = _magic(af, Cf, pv[6], pv[8], tangent_floor)
            Fr, ctr = _magic(ar, Cr, pv[7], pv[9], tangent_floor)
            dFf = dFr = ped = 0.0
            if combined:
                ped = U[k, 1]
                lam_f, dlam_f = _scale(ped, pv[10], pv[12], pv[14], consts[3], consts[4],
                                       consts[5])
                lam_r, dlam_r = _scale(ped, pv[11], pv[13], pv[15], consts[3], consts[4],
                                       consts[5])
                dFf, dFr = dlam_f * Ff, dlam_r * Fr
                Ff, ctf, Fr, ctr = lam_f * Ff, lam_f * ctf, lam_r * Fr, lam_r * ctr
            a, b = ctf + ctr, ctf * lf - ctr * lr
            c = ctf * lf * lf + ctr * lr * lr
            F0f, F0r = Ff - ctf * af, Fr - ctr * ar
        else:
            a, b, c = Cf + Cr, Cf * lf - Cr * lr, Cf * lf * lf + Cr * lr * lr
            Ff, Fr = Cf * af, Cr * ar
        forces[0, k], forces[1, k] = Ff, Fr
        one = 1.0 - kp * e1
        active = one > ke_min
        g = one if active else ke_min
        ce, se = math.cos(e2), math.sin(e2)
        num = vx - de1 * se
        iden = 1.0 / (ce * g)
        a_e1v = (a * de1 + b * de2) / m * iV * iV - 2.0 * V * kp if fast else 0.0
        a_e2v = (b * de1 + c * de2) / Iz * iV * iV if fast else 0.0
        a_se2 = -de1 / g + num * se * iden / ce
        a_se1 = num * kp * iden / g if active else 0.0
        Mk[_DE1, _DE1] = -a / m * iV
        Mk[_DE1, _DE2] = -b / m * iV
        Mk[_DE1, _VX] = a_e1v
        Mk[_DE2, _DE1] = -b / Iz * iV
        Mk[_DE2, _DE2] = -c / Iz * iV
        Mk[_DE2, _VX] = a_e2v
        Mk[_S, _VX] = iden
        Mk[_S, _DE1] = -se * iden
        Mk[_S, _E2] = a_se2
        Mk[_S, _E1] = a_se1
        r1 = -(b / m + V * V) * kp - a_e1v * vx
        r2 = -c / Iz * kp - a_e2v * vx
        if saturating:
            Mk[_DE1, _E2] = a / m
            Mk[_DE1, _DELTA] = ctf / m
            Mk[_DE2, _E2] = b / Iz
            Mk[_DE2, _DELTA] = ctf * lf / Iz
            r1 += (F0f + F0r) / m
            r2 += (lf * F0f - lr * F0r) / Iz
            if combined:
                b1, b2 = (dFf + dFr) / m, (lf * dFf - lr * dFr) / Iz
                Mk[_DE1, _NX + 1] = b1
                Mk[_DE2, _NX + 1] = b2
                r1 -= b1 * ped
                r2 -= b2 * ped
        Mk[_DE1, _ONE] = r1
        Mk[_DE2, _ONE] = r2
        Mk[_S, _ONE] = -a_se2 * e2 - a_se1 * e1
        for i in range(_NX):
            for j in range(_ONE + 1):
                Mk[i, j] *= h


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
    n = dseg.shape[0]
    k = min(max(math.floor(s / hs), 0), n - 1)
    u = s - k * hs
    d1x = (dseg[k, 0, 0] * u + dseg[k, 1, 0]) * u + dseg[k, 2, 0]
    d1y = (dseg[k, 0, 1] * u + dseg[k, 1, 1]) * u + dseg[k, 2, 1]
    d2x = dseg[k, 3, 0] * u + dseg[k, 1, 0]
    d2y = dseg[k, 3, 1] * u + dseg[k, 1, 1]
    return (d1x * d2y - d1y * d2x) / math.pow(math.sqrt(d1x * d1x + d1y * d1y), 3.0)


@njit(cache=True)
def model_f(x: np.ndarray, d: float, ped: float, kp: float, pv: np.ndarray, saturating: bool,
            combined: bool, consts: np.ndarray, out: np.ndarray) -> None:
    """``out`` = dx/dt of the controller model at state ``x`` (7,), steering command ``d``
    (rad), model pedal ``ped`` and curvature ``kp`` (1/m): the arithmetic of ``model._f_scalar``."""
    m, Iz, lf, lr, Cf, Cr = pv[0], pv[1], pv[2], pv[3], pv[4], pv[5]
    e1, de1, e2, de2, vx, da = x[_E1], x[_DE1], x[_E2], x[_DE2], x[_VX], x[_DELTA]
    V = max(consts[0], vx)
    one = max(1.0 - kp * e1, consts[1])
    if saturating:
        Df, Dr, sf, sr = pv[6], pv[7], pv[8], pv[9]
        Ff = Df * math.sin(sf * math.atan(Cf / (sf * Df) * (da - (de1 + lf * de2) / V + e2
                                                            - lf * kp)))
        Fr = Dr * math.sin(sr * math.atan(Cr / (sr * Dr) * (-(de1 - lr * de2) / V + e2
                                                            + lr * kp)))
        if combined:
            lam_f, _ = _scale(ped, pv[10], pv[12], pv[14], consts[3], consts[4], consts[5])
            lam_r, _ = _scale(ped, pv[11], pv[13], pv[15], consts[3], consts[4], consts[5])
            Ff, Fr = lam_f * Ff, lam_r * Fr
        dde1 = (Ff + Fr) / m - V * V * kp
        dde2 = (lf * Ff - lr * Fr) / Iz
    else:
        a, b, c = Cf + Cr, Cf * lf - Cr * lr, Cf * lf**2 + Cr * lr**2
        dde1 = (-a * de1 / V + a * e2 - b * de2 / V + Cf * da) / m - (b / m + V * V) * kp
        dde2 = (-b * de1 / V + b * e2 - c * de2 / V + Cf * lf * da) / Iz - c * kp / Iz
    out[0] = de1
    out[1] = dde1
    out[2] = de2
    out[3] = dde2
    out[4] = pv[16] * ped - pv[17] * vx
    out[5] = (vx - de1 * math.sin(e2)) / (math.cos(e2) * one)
    out[6] = pv[18] * (d - da)


@njit(cache=True)
def rollout_steps(x0: np.ndarray, U: np.ndarray, steps: np.ndarray, max_step: float,
                  kap: np.ndarray, dseg: np.ndarray, hs: float, length: float, closed: bool,
                  pv: np.ndarray, saturating: bool, combined: bool, consts: np.ndarray,
                  X: np.ndarray) -> None:
    """RK4 rollout of ``model.rollout``: ``X[k + 1]`` after step ``k`` of ``steps[k]`` seconds
    under ``U[k]``, each split into ``ceil(steps[k] / max_step)`` sub-steps. The curvature of
    a sub-step is ``kap[min(k, len - 1)]`` when ``kap`` is not empty, else the spline's at the
    sub-step's start (:func:`spline_curvature`)."""
    n = steps.shape[0]
    x = x0.copy()
    X[0] = x
    k1, k2, k3, k4 = np.empty(7), np.empty(7), np.empty(7), np.empty(7)
    xt = np.empty(7)
    for k in range(n):
        d, ped = U[k, 0], U[k, 1]
        m_sub = max(1, math.ceil(steps[k] / max_step - 1e-9))
        h = steps[k] / m_sub
        hh = 0.5 * h
        h6 = h / 6.0
        for _ in range(m_sub):
            if kap.shape[0] > 0:
                kp = kap[min(k, kap.shape[0] - 1)]
            else:
                kp = spline_curvature(x[_S], dseg, hs, length, closed)
            model_f(x, d, ped, kp, pv, saturating, combined, consts, k1)
            for i in range(7):
                xt[i] = x[i] + hh * k1[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, consts, k2)
            for i in range(7):
                xt[i] = x[i] + hh * k2[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, consts, k3)
            for i in range(7):
                xt[i] = x[i] + h * k3[i]
            model_f(xt, d, ped, kp, pv, saturating, combined, consts, k4)
            for i in range(7):
                x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        X[k + 1] = x


# --- the delay shift's replay of the low-level law (compensation.DelayCompensation.predict) ----
#: kinds of a replayed tick (dartmpc.runtime.law: no plan, plan run out, plan without / with
#: tube feedback on the error in flight, with feedback on the predicted state)
NO_PLAN, UNDERRUN, OPEN, FLIGHT, PREDICTED = 0, 1, 2, 3, 4


@njit(cache=True)
def replay_steps(x0: np.ndarray, t: float, h: float, d: float, lag: float, kind: np.ndarray,
                 ubar: np.ndarray, K: np.ndarray, xbar: np.ndarray, e_flight: np.ndarray,
                 hold: float, delta_max: float, brake: float, gains: np.ndarray,
                 s_period: float, time_eps: float, dseg: np.ndarray, hs: float,
                 length: float, closed: bool, pv: np.ndarray, saturating: bool,
                 combined: bool, consts: np.ndarray, X: np.ndarray) -> None:
    """``X[i + 1]``: the controller state after replaying tick ``i`` of the low-level law
    (``runtime.law.issue``) from ``x0`` at ``t``: tick ``i`` issues at ``τ = t + i h − lag``
    and acts for ``min(h, d − i h)`` seconds (one RK4 step, curvature from the spline at its
    start). Per tick the caller looked up the plan in force (``kind``, ``ubar`` (n, 2),
    ``K`` (n, 2, 7), ``xbar`` (n, 7) = x̄(τ)); ``e_flight`` the measured error of the
    commands in flight; the predicted error is ``x(τ) − x̄(τ)`` with x(τ) interpolated in
    ``X`` and ``s`` wrapped to ±``s_period``/2 (``s_period`` ≤ 0: open)."""
    n = kind.shape[0]
    X[0] = x0
    x = x0.copy()
    e = np.empty(7)
    k1, k2, k3, k4, xt = np.empty(7), np.empty(7), np.empty(7), np.empty(7), np.empty(7)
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
                    for c in range(7):
                        e[c] = e_flight[c]
                else:
                    tau = t + i * h - lag
                    q = (tau - t) / h
                    j = min(math.floor(q + time_eps / h), i)
                    for c in range(7):
                        xq = X[j, c] if j + 1 >= i + 1 else X[j, c] + (q - j) * (X[j + 1, c]
                                                                                 - X[j, c])
                        e[c] = xq - xbar[i, c]
                    if s_period > 0.0:
                        e[_S] = (e[_S] + 0.5 * s_period) % s_period - 0.5 * s_period
                fb0 = 0.0
                fb1 = 0.0
                for c in range(7):
                    fb0 += K[i, 0, c] * e[c]
                    fb1 += K[i, 1, c] * e[c]
                dl, p = dl + fb0, p + fb1
        dl = min(max(dl, -delta_max), delta_max)
        p = min(max(p, -1.0), 1.0)
        if not (math.isfinite(dl) and math.isfinite(p)):
            dl, p = hold, brake
        hold = dl
        p *= gains[0] if p >= 0 else gains[1]
        dur = min(h, d - i * h)
        kp = spline_curvature(x[_S], dseg, hs, length, closed)
        model_f(x, dl, p, kp, pv, saturating, combined, consts, k1)
        for c in range(7):
            xt[c] = x[c] + 0.5 * dur * k1[c]
        model_f(xt, dl, p, kp, pv, saturating, combined, consts, k2)
        for c in range(7):
            xt[c] = x[c] + 0.5 * dur * k2[c]
        model_f(xt, dl, p, kp, pv, saturating, combined, consts, k3)
        for c in range(7):
            xt[c] = x[c] + dur * k3[c]
        model_f(xt, dl, p, kp, pv, saturating, combined, consts, k4)
        for c in range(7):
            x[c] = x[c] + dur / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
        X[i + 1] = x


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
                       centre: np.ndarray, lim: np.ndarray, pv: np.ndarray, saturating: bool,
                       combined: bool, consts: np.ndarray, X: np.ndarray, U: np.ndarray
                       ) -> bool:
    """``guard.policy_rollout_stepwise`` in one call: per step the features of
    ``policy.features`` (the reference's spline tables ``seg`` / ``dseg``, its speed profile
    ``np.interp`` on ``s_knots`` / ``v_knots``), the MLP (:func:`mlp_forward`), the command
    clipped to ``±lim`` and one RK4 step of :func:`rollout_steps` (curvature from the spline).
    Fills ``X`` (N+1, 7), ``U`` (N, 2); False when features leave float32's range, the policy's
    output is not finite or the state diverges (the stepwise rollout's None)."""
    N = U.shape[0]
    for i in range(7):
        if not math.isfinite(x0[i]):
            return False   # (a NaN arc length would index the spline tables out of bounds)
    X[0] = x0
    xi = np.empty(5, dtype=np.float32)
    u = np.empty(2)
    steps = np.full(1, dt)
    no_kap = np.empty(0)
    Xs = np.empty((2, 7))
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
        rollout_steps(X[k], U[k:k + 1], steps, max_step, no_kap, dseg, hs, length, closed, pv,
                      saturating, combined, consts, Xs)
        for i in range(7):
            if not math.isfinite(Xs[1, i]):
                return False
            X[k + 1, i] = Xs[1, i]
    return True
