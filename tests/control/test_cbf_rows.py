"""Collision and region CBF rows: linearisation, safety of satisfying trajectories, layouts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.traffic.cbf import (
    collision_cbf_rows,
    collision_h,
    collision_step_rows,
    gamma_from_lambda,
    linearise_collision_h,
    pack_step_rows,
    region_cbf_rows,
    region_step_rows,
    safe_distances,
)
from dartmpc.errors import ConfigError

DS, DE = 7.0, 2.5
finite = {"allow_nan": False, "allow_infinity": False}

I = MODEL.index


def nominal(n1, s0=0.0, v=20.0, dt=0.1, e=0.0):
    x = np.zeros((n1, MODEL.nx))
    x[:, I.S] = s0 + v * dt * np.arange(n1)
    x[:, I.E1] = e
    x[:, 4] = v
    return x


@settings(max_examples=60, deadline=None)
@given(s=st.floats(-30, 30, **finite), e=st.floats(-6, 6, **finite),
       so=st.floats(-5, 5, **finite), eo=st.floats(-3, 3, **finite))
def test_linearisation_matches_finite_differences_outside(s, e, so, eo):
    h = collision_h(s, e, so, eo, DS, DE)
    if h <= 1e-3:
        return
    g_s, g_e, c = linearise_collision_h(np.array(s), np.array(e), so, eo, DS, DE)
    eps = 1e-6
    def hf(ss, ee):
        return collision_h(ss, ee, so, eo, DS, DE)

    fd_s = (hf(s + eps, e) - hf(s - eps, e)) / (2 * eps)
    fd_e = (hf(s, e + eps) - hf(s, e - eps)) / (2 * eps)
    assert g_s == pytest.approx(fd_s, rel=1e-6, abs=1e-8)
    assert g_e == pytest.approx(fd_e, rel=1e-6, abs=1e-8)
    assert g_s * s + g_e * e + c == pytest.approx(h, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(s=st.floats(-30, 30, **finite), e=st.floats(-6, 6, **finite),
       zs=st.floats(-30, 30, **finite), ze=st.floats(-6, 6, **finite))
def test_linearisation_underestimates_everywhere(s, e, zs, ze):
    """Also when linearised inside the ellipse: then h̃ >= 0 lies outside the ellipse."""
    g_s, g_e, c = linearise_collision_h(np.array(s), np.array(e), 0.0, 0.0, DS, DE)
    assert collision_h(zs, ze, 0.0, 0.0, DS, DE) >= g_s * zs + g_e * ze + c - 1e-9
    if collision_h(s, e, 0.0, 0.0, DS, DE) < 0:
        assert g_s * s + g_e * e + c < 0  # the inside point itself is excluded


def test_centre_point_linearises_to_the_left():
    g_s, g_e, c = linearise_collision_h(np.array(3.0), np.array(1.0), 3.0, 1.0, DS, DE)
    assert g_s == 0.0 and g_e > 0.0
    assert g_e * (1.0 + DE) + c == pytest.approx(0.0)  # tangent at the left vertex


def test_rows_equal_the_discrete_cbf_combination():
    n1, gamma = 12, 0.25
    x_nom = nominal(n1, e=0.3)
    so = 30.0 + 10.0 * 0.1 * np.arange(n1)
    eo = np.full(n1, -0.5)
    R = collision_cbf_rows(x_nom, so[None], eo[None], DS, DE, gamma=gamma)
    assert R.rows.shape == (n1 - 1, MODEL.nx * n1) and R.kind == "collision"
    rng = np.random.default_rng(0)
    x = x_nom + rng.normal(0, 0.5, x_nom.shape)
    g_s, g_e, c = linearise_collision_h(x_nom[:, I.S], x_nom[:, I.E1], so, eo, DS, DE)
    hl = g_s * x[:, I.S] + g_e * x[:, I.E1] + c
    q = 1 - gamma
    expect = np.r_[hl[1] - q * hl[0], hl[2:] - 2 * q * hl[1:-1] + q * q * hl[:-2]]
    np.testing.assert_allclose(R.residual(x), expect, atol=1e-9)
    np.testing.assert_array_equal(R.step, np.r_[0, np.arange(n1 - 2)])  # first step of a row


def lp_extreme_trajectory(rows, lb, x0, n1, cost, s_nom):
    """Vertex of {rows X >= lb, x_0 fixed, s/e1 in a box} minimising cost over (s, e1)."""
    cols = [k * MODEL.nx + i for k in range(1, n1) for i in (I.S, I.E1)]
    Xfix = np.zeros(MODEL.nx * n1)
    Xfix[:MODEL.nx] = x0
    G = rows[:, cols]
    rhs = lb - rows @ Xfix
    bounds = []
    for k in range(1, n1):
        bounds += [(s_nom[k] - 40, s_nom[k] + 40), (-8, 8)]
    res = linprog(cost, A_ub=-G, b_ub=-rhs, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    X = Xfix.copy()
    X[cols] = res.x
    return X.reshape(n1, MODEL.nx)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    e0=st.floats(-4, 4, **finite), gap=st.floats(10, 40, **finite),
    vo=st.floats(0, 25, **finite), eo=st.floats(-3, 3, **finite),
    gamma=st.floats(0.05, 1.0, **finite), seed=st.integers(0, 10_000),
    per_step=st.booleans(),
)
def test_trajectories_satisfying_the_rows_stay_safe(e0, gap, vo, eo, gamma, seed, per_step):
    """The previous nominal follows the opponent at a constant gap (a safe nominal, as the
    MPC's last solution is); an LP vertex of the rows is an extreme trajectory: still h >= 0."""
    n1 = 16
    x_nom = nominal(n1, v=vo, e=e0)
    so = gap + vo * 0.1 * np.arange(n1)
    eo_t = np.full(n1, eo)
    if per_step:
        R = collision_step_rows(x_nom, so[None], eo_t[None], DS, DE, gamma=gamma)
        N = n1 - 1
        rows = np.zeros((N, MODEL.nx * n1))
        for k in range(N):
            rows[k, (k + 1) * MODEL.nx:(k + 2) * MODEL.nx] = -R.A[k, 0]
        lb = -R.b[:, 0]
    else:
        R = collision_cbf_rows(x_nom, so[None], eo_t[None], DS, DE, gamma=gamma)
        rows, lb = R.rows, R.lb
    assert np.all(rows @ x_nom.ravel() >= lb - 1e-9)  # the nominal itself satisfies them
    cost = np.random.default_rng(seed).normal(size=2 * (n1 - 1))
    X = lp_extreme_trajectory(rows, lb, x_nom[0], n1, cost, x_nom[:, I.S])
    assert X is not None
    h = collision_h(X[:, I.S], X[:, I.E1], so, eo_t, DS, DE)
    assert np.all(h >= -1e-7)


def test_rows_at_a_safe_nominal_are_the_exact_discrete_cbf():
    """Linearised at points outside the ellipse, the rows evaluated on the nominal equal the
    discrete CBF conditions of the true h there."""
    n1, gamma = 10, 0.4
    x_nom = nominal(n1, v=15.0, e=-2.0)
    so, eo = 40.0 + 5.0 * 0.1 * np.arange(n1), np.full(n1, 1.0)
    h = collision_h(x_nom[:, I.S], x_nom[:, I.E1], so, eo, DS, DE)
    assert np.all(h > 0)
    q = 1 - gamma
    expect = np.r_[h[1] - q * h[0], h[2:] - 2 * q * h[1:-1] + q * q * h[:-2]]
    R = collision_cbf_rows(x_nom, so[None], eo[None], DS, DE, gamma=gamma)
    np.testing.assert_allclose(R.residual(x_nom), expect, rtol=1e-12, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(gamma=st.floats(0.05, 1.0, **finite), seed=st.integers(0, 10_000),
       per_step=st.booleans())
def test_region_rows_keep_trajectories_inside(gamma, seed, per_step):
    A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.6, 0.8]])
    b = np.array([40.0, 5.0, 3.0, 3.0, 20.0])
    n1 = 11
    x_nom = nominal(n1, v=10.0)
    if per_step:
        R = region_step_rows(A, b, x_nom, gamma=gamma)
        rows = np.zeros(((n1 - 1) * A.shape[0], MODEL.nx * n1))
        for k in range(n1 - 1):
            rows[k * 5:(k + 1) * 5, (k + 1) * MODEL.nx:(k + 2) * MODEL.nx] = -R.A[k]
        lb = -R.b.ravel()
    else:
        R = region_cbf_rows(A, b, n1, gamma=gamma)
        rows, lb = R.rows, R.lb
        assert R.rows.shape == (5 * (n1 - 1), MODEL.nx * n1)
    cost = np.random.default_rng(seed).normal(size=2 * (n1 - 1))
    X = lp_extreme_trajectory(rows, lb, x_nom[0], n1, cost, x_nom[:, I.S])
    assert X is not None
    z = X[:, [I.S, I.E1]]
    assert np.all(z @ A.T <= b + 1e-7)


def test_region_rows_follow_the_paper_form():
    """h_i = a_i s + b_i e1 + c_i with (a, b, c) = (-A_i, b_i): h(z_{k+1}) >= (1-γ) h(z_k)."""
    A = np.array([[0.6, 0.8]])
    b = np.array([5.0])
    R = region_cbf_rows(A, b, 3, gamma=0.5)
    x = nominal(3, v=10.0, e=1.0)
    h = b[0] - x[:, [I.S, I.E1]] @ A[0]
    np.testing.assert_allclose(R.residual(x), h[1:] - 0.5 * h[:-1])


def test_far_opponents_give_no_rows_and_wrap_is_handled():
    x_nom = nominal(6, s0=995.0)
    far = collision_cbf_rows(x_nom, np.full((1, 6), 500.0), np.zeros((1, 6)), DS, DE,
                             track_length=1000.0)
    assert far.rows.shape == (0, MODEL.nx * 6)
    so = np.mod(1010.0 + np.arange(6), 1000.0)  # wrapped, 15 m ahead
    wrapped = collision_cbf_rows(x_nom, so[None], np.zeros((1, 6)), DS, DE, track_length=1000.0)
    plain = collision_cbf_rows(x_nom, (1010.0 + np.arange(6))[None], np.zeros((1, 6)), DS, DE)
    np.testing.assert_allclose(wrapped.rows, plain.rows)
    np.testing.assert_allclose(wrapped.lb, plain.lb)


def test_pack_step_rows_pads_and_keeps_the_tightest():
    x_nom = nominal(5, v=10.0)
    A = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    b = np.array([100.0, 1.0, 3.0])  # margins at e1 = 0: 100 - s, 1, 3
    part = region_step_rows(A, b, x_nom, gamma=1.0)
    packed = pack_step_rows([part], 2, x_nom)
    assert packed.A.shape == (4, 2, MODEL.nx)
    np.testing.assert_allclose(packed.b, np.tile([1.0, 3.0], (4, 1)))
    padded = pack_step_rows([part], 5, x_nom)
    assert np.all(np.isinf(padded.b[:, 3:])) and np.all(padded.A[:, 3:] == 0)
    assert np.all(padded.margin(x_nom)[:, :3] > 0)


def test_helpers():
    assert gamma_from_lambda(3.0, 0.1) == pytest.approx(1 - np.exp(-0.3))
    d_s, d_e = safe_distances(4.6, 2.0, 4.0, 1.8, 0.5)
    hs, he = 0.5 * (4.6 + 4.0) + 0.5, 0.5 * (2.0 + 1.8) + 0.5
    assert collision_h(hs, he, 0.0, 0.0, d_s, d_e) <= 1e-12  # the box corner is covered
    with pytest.raises(ConfigError):
        gamma_from_lambda(0.0, 0.1)
    with pytest.raises(ConfigError):
        collision_cbf_rows(nominal(4), np.zeros((1, 3)), np.zeros((1, 3)), DS, DE)
    with pytest.raises(ConfigError):
        region_cbf_rows(np.zeros((2, 2)), np.zeros(3), 4)


def test_step_rows_make_the_tube_mpc_avoid_an_obstacle():
    """The packed rows plug into TubeMPC's extra-row hook: its nominal then keeps h >= 0."""
    from dataclasses import replace

    from dartmpc.control.model.dynamics import ControllerParams, discretize
    from dartmpc.control.qp.tube_mpc import MPCConfig, QPData, TubeMPC

    p = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3,
                         K_delta=11.0, K_p=7.0, K_f=0.02, delta_max=0.4, delta_rate_max=1.2,
                         width=2.0, length=4.6)
    cfg = MPCConfig(N=20, dt=0.05, max_extra_rows=4)
    N, dt, v = cfg.N, cfg.dt, 20.0
    x0 = np.array([0.0, 0.0, 0.0, 0.0, v, 10.0, 0.0])
    x_nom = np.tile(x0, (N + 1, 1))
    x_nom[:, I.S] += v * dt * np.arange(N + 1)  # previous nominal: straight through the obstacle
    A, B, c = discretize(x_nom[:-1], np.zeros((N, 2)), np.zeros(N), p, dt)
    x_ref = np.zeros((N + 1, MODEL.nx))
    x_ref[:, 4] = v
    d = QPData(
        x_init=x0, A=A, B=B, c=c, x_ref=x_ref, u_lb=np.tile([-0.4, -1.0], (N, 1)),
        u_ub=np.tile([0.4, 1.0], (N, 1)), u_prev=np.zeros(2), du_max=np.array([1.2 * dt, 5 * dt]),
        steer_lag_max=np.full(N, 1.2 / 11.0), e1_left=np.full(N, 4.0), e1_right=np.full(N, 4.0),
        cbf_left=np.full(N, 4.0), cbf_right=np.full(N, 4.0),
        box_lb=np.tile([-0.8, 0.0], (N, 1)), box_ub=np.tile([0.8, 90.0], (N, 1)))
    so, eo = np.full((1, N + 1), 34.0), np.full((1, N + 1), 0.3)
    free = TubeMPC(cfg).solve(d)
    assert collision_h(free.x[:, I.S], free.x[:, I.E1], so[0], eo[0], 6.0, 2.2).min() < 0
    rows = pack_step_rows([collision_step_rows(x_nom, so, eo, 6.0, 2.2)], cfg.max_extra_rows,
                          x_nom)
    sol = TubeMPC(cfg).solve(replace(d, extra_A=rows.A, extra_b=rows.b))
    assert sol.ok and sol.slack_max < 1e-3
    assert collision_h(sol.x[:, I.S], sol.x[:, I.E1], so[0], eo[0], 6.0, 2.2).min() >= -1e-3
