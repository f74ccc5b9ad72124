"""The guard's per-cycle arithmetic without numpy's wrappers (issue 19, pbspeed) gives the
same bits as the numpy expressions it replaced (copied here as the reference): the
linearisation states' clip, the braking speeds, the stop-under-brake test, the QP bounds and
the data check, on random data with NaN, ±inf and signed zeros."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fakes import race_car_params
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.compensation import model_params_for
from dartmpc.control.learned.guard import (
    LIN_RATE_MAX,
    GuardConfig,
    SafetyGuard,
    _valid,
    braking_speeds,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.pedal import PedalMap
from dartmpc.track import Track

I = MODEL.index
SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e-300, -1e-300]


def _track() -> Track:
    s = np.linspace(0.0, 400.0, 81)
    return Track.from_centerline("wavy", np.column_stack([s, 4.0 * np.sin(s / 40.0)]), 4.0,
                                 4.0, closed=False)


def _guard(brake_stable=(40.0, 0.2), pedal=None) -> SafetyGuard:
    p = race_car_params()
    pedal = PedalMap(1.1, 0.9) if pedal is None else pedal
    return SafetyGuard(_track(), p, model_params_for("full", p), GuardConfig(),
                       speed_limit=lambda s: np.full(np.shape(s), 30.0),
                       brake_stable=brake_stable, pedal=pedal)


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _ref_linearisation_states(X_hat, wl, wr, cfg):
    X = X_hat.copy()
    X[1:, I.E1] = np.clip(X[1:, I.E1], -np.maximum(wr[1:], 0.0), np.maximum(wl[1:], 0.0))
    X[1:, I.E2] = np.clip(X[1:, I.E2], -cfg.e2_max, cfg.e2_max)
    X[:, I.VX] = np.clip(X[:, I.VX], 0.0, cfg.v_max)
    X[:, I.DE1] = np.clip(X[:, I.DE1], -LIN_RATE_MAX[0], LIN_RATE_MAX[0])
    X[:, I.DE2] = np.clip(X[:, I.DE2], -LIN_RATE_MAX[1], LIN_RATE_MAX[1])
    return X


def _ref_braking_speeds(v0, pedal0, N, dt, K_p, K_f, pedal_rate, floor=-1.0):
    pedal = np.maximum(min(floor, pedal0), pedal0 - pedal_rate * dt * np.arange(1, N + 1))
    a = np.exp(-K_f * dt)
    gain = dt if K_f == 0 else (1.0 - a) / K_f
    v = np.empty(N)
    vk = float(v0)
    for k in range(N):
        vk = a * vk + gain * K_p * pedal[k]
        v[k] = vk
    return v


def _ref_stops_under_brake(g, v0, pedal0):
    cfg, m = g.cfg, g.model
    p0 = float(g.pedal.model_pedal(pedal0))
    top = float(g.pedal.model_pedal(1.0))
    ped = np.minimum(top, p0 + cfg.pedal_rate * cfg.dt * np.arange(1, cfg.N + 1))
    a = math.exp(-m.K_f * cfg.dt)
    gain = cfg.dt if m.K_f == 0 else (1.0 - a) / m.K_f
    v = v0
    for pk in ped:
        v = a * v + gain * m.K_p * pk
        if v < 0.0:
            return True
        if pk >= 0.0:
            return False
    return False


def _with_specials(rng, a, share=0.2):
    a = a.copy()
    flat = a.reshape(-1)
    hit = rng.random(flat.size) < share
    flat[hit] = rng.choice(SPECIAL, int(hit.sum()))
    return a


@pytest.mark.parametrize("seed", range(20))
def test_linearisation_states_equal_the_per_column_clips(seed):
    g = _guard()
    rng = np.random.default_rng(seed)
    n = g.cfg.N + 1
    X = rng.normal(0.0, 1.0, (n, MODEL.nx)) * [3.0, 30.0, 1.5, 5.0, 60.0, 100.0, 0.5]
    wl, wr = rng.normal(1.0, 2.0, n), rng.normal(1.0, 2.0, n)
    if seed % 2:
        X, wl, wr = _with_specials(rng, X), _with_specials(rng, wl), _with_specials(rng, wr)
    for _ in range(2):   # the bound buffers are reused: a second call on other lane widths
        got = g._linearisation_states(X, wl, wr)
        assert _same(got, _ref_linearisation_states(X, wl, wr, g.cfg))
        wl, wr = wr, wl
    # another horizon length than the guard's: bounds built for it
    got = g._linearisation_states(X[:7], wl[:7], wr[:7])
    assert _same(got, _ref_linearisation_states(X[:7], wl[:7], wr[:7], g.cfg))


@settings(max_examples=200, deadline=None)
@given(v0=st.floats(-5.0, 90.0), pedal0=st.floats(-1.5, 1.5), N=st.integers(0, 30),
       K_f=st.sampled_from([0.0, 0.05, 0.3]), floor=st.sampled_from([-1.0, -0.2, -0.0]))
def test_braking_speeds_equal_the_numpy_loop(v0, pedal0, N, K_f, floor):
    got = braking_speeds(v0, pedal0, N, 0.05, 9.0, K_f, 5.0, floor=floor)
    assert _same(got, _ref_braking_speeds(v0, pedal0, N, 0.05, 9.0, K_f, 5.0, floor=floor))


@settings(max_examples=200, deadline=None)
@given(v0=st.floats(0.0, 6.0), pedal0=st.floats(-1.0, -1e-6))
def test_stops_under_brake_equals_the_numpy_loop(v0, pedal0):
    for g in (_FAST_GUARDS[0], _FAST_GUARDS[1]):
        assert g._stops_under_brake(v0, pedal0) == _ref_stops_under_brake(g, v0, pedal0)


_FAST_GUARDS = (_guard(), _guard(brake_stable=None, pedal=PedalMap()))


def _ref_bounds(g, X_hat, u_start_in):
    """The bounds part of the previous ``qp_data`` (u_lb, u_ub, u_start, box_lb, box_ub)."""
    cfg, p = g.cfg, g.params
    N = cfg.N
    lim = np.array([p.delta_max, 1.0])
    lag = p.delta_rate_max / p.K_delta
    du = np.array([p.delta_rate_max * cfg.dt, cfg.pedal_rate * cfg.dt])
    u_start = np.clip(np.asarray(u_start_in, dtype=float).reshape(MODEL.nu), -lim, lim)
    x_init = X_hat[0].copy()
    if x_init[I.VX] <= 0.0:
        x_init[I.VX] = 0.0
        u_start[1] = max(u_start[1], 0.0)
    elif u_start[1] < 0.0 and _ref_stops_under_brake(g, float(x_init[I.VX]), u_start[1]):
        u_start[1] = 0.0
    if abs(u_start[0] - X_hat[0, I.DELTA]) > lag + du[0]:
        u_start = np.array([X_hat[0, I.DELTA], u_start[1]])
    u_lb = np.tile(-lim, (N, 1))
    u_lb[:, 1] = g.pedal_floor(X_hat[:N, I.VX])
    u_start[1] = max(u_start[1], u_lb[0, 1])
    u_ub = np.tile(lim, (N, 1))
    for u in (u_lb, u_ub, u_start[None]):
        u[:, 1] = g.pedal.model_pedal(u[:, 1])
    v0, m = float(x_init[I.VX]), g.model
    v_brake = _ref_braking_speeds(v0, float(u_start[1]), N, cfg.dt, m.K_p, m.K_f,
                                  cfg.pedal_rate,
                                  floor=float(g.pedal.model_pedal(g.pedal_floor(v0))))
    return u_lb, u_ub, u_start, v_brake


@pytest.mark.parametrize("seed", range(16))
@pytest.mark.parametrize("which", [0, 1])
def test_qp_data_bounds_equal_the_tiled_ones(seed, which):
    g = _FAST_GUARDS[which]
    rng = np.random.default_rng(100 + seed)
    N = g.cfg.N
    X = np.zeros((N + 1, MODEL.nx))
    X[:, I.S] = 10.0 + np.cumsum(rng.uniform(0.0, 2.0, N + 1))
    X[:, I.VX] = rng.choice([0.0, -0.3, 0.4, 2.0, 35.0, 41.0, 60.0]) + rng.normal(0, 3, N + 1)
    X[:, I.DELTA] = rng.normal(0.0, 0.05, N + 1)
    U = np.column_stack([rng.normal(0.0, 0.05, N), rng.uniform(-1.0, 1.0, N)])
    u_start = np.array([rng.normal(0.0, 0.3), rng.choice([-1.0, -0.3, -0.0, 0.0, 0.5, 1.4])])
    d = g.qp_data(X, U, u_start)
    u_lb, u_ub, u_prev, v_brake = _ref_bounds(g, X, u_start)
    assert _same(d.u_lb, u_lb) and _same(d.u_ub, u_ub) and _same(d.u_prev, u_prev)
    box_lb = np.tile([-g.cfg.e2_max, 0.0], (N, 1))
    assert _same(d.box_lb, box_lb)
    assert _same(d.box_ub[:, 0], np.full(N, g.cfg.e2_max))
    v_lim = g.cfg.speed_cap * np.full(N, 30.0)
    from dartmpc.control.learned.guard import speed_cap

    v_ub = speed_cap(v_lim, v_brake, max(float(X[0, I.VX]), 0.0), g.cfg.cap_decel, g.cfg.v_max)
    assert _same(d.box_ub, np.column_stack([np.full(N, g.cfg.e2_max), v_ub]))
    d.box_lb[0, 0] = 99.0   # a copy per call
    assert g.qp_data(X, U, u_start).box_lb[0, 0] == -g.cfg.e2_max


def _ref_valid(d):
    small = np.concatenate((d.x_init, d.u_prev, d.e1_left, d.e1_right, d.cbf_left, d.cbf_right))
    if not np.isfinite(small).all():
        return False
    model = (d.A, d.B, d.c, d.x_ref) if d.extra_A is None else (d.A, d.B, d.c, d.x_ref,
                                                                  d.extra_A)
    if not all(float(np.abs(a).max()) <= 1e6 for a in model):
        return False
    return d.extra_b is None or not bool(np.any(np.isnan(d.extra_b) | (d.extra_b == -np.inf)))


@pytest.mark.parametrize("field", ["A", "B", "c", "x_ref", "x_init", "e1_left"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 2e6, -2e6, 1e6, -1e6])
def test_valid_decides_as_the_per_array_check(field, value):
    from dataclasses import replace

    g = _FAST_GUARDS[0]
    N = g.cfg.N
    X = np.zeros((N + 1, MODEL.nx))
    X[:, I.VX], X[:, I.S] = 20.0, np.linspace(5.0, 25.0, N + 1)
    d = g.qp_data(X, np.zeros((N, 2)), np.zeros(2))
    assert _valid(d) and _ref_valid(d)
    arr = np.array(getattr(d, field), dtype=float)
    arr.reshape(-1)[arr.size // 2] = value
    bad = replace(d, **{field: arr})
    assert _valid(bad) == _ref_valid(bad)
    if not math.isfinite(value) or (abs(value) > 1e6 and field in ("A", "B", "c", "x_ref")):
        assert not _valid(bad)
    else:
        assert _valid(bad)
