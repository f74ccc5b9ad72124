"""TubeMPC: the fixed-pattern OSQP QP of Plan A (pure numpy data, no simulator)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from osqp import SolverStatus

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, discretize
from dartmpc.control.qp.tube_mpc import MPCConfig, QPData, QPRefusal, TubeMPC
from dartmpc.errors import ConfigError

I = MODEL.index

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.0, K_f=0.02, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)
CFG = MPCConfig(N=20, dt=0.05, max_extra_rows=2)


def make_data(cfg: MPCConfig, x0, *, v=20.0, kappa=0.0, lane=4.0, dmax=0.4) -> QPData:
    N, dt = cfg.N, cfg.dt
    X = np.tile(np.asarray(x0, float), (N, 1))
    X[:, I.S] += v * dt * np.arange(N)
    A, B, c = discretize(X, np.zeros((N, 2)), np.full(N, kappa), P, dt)
    x_ref = np.zeros((N + 1, 7))
    x_ref[:, I.VX] = v
    return QPData(
        x_init=np.asarray(x0, float), A=A, B=B, c=c, x_ref=x_ref,
        u_lb=np.tile([-dmax, -1.0], (N, 1)), u_ub=np.tile([dmax, 1.0], (N, 1)),
        u_prev=np.zeros(2), du_max=np.array([1.2 * dt, 5 * dt]),
        steer_lag_max=np.full(N, 1.2 / 11.0),
        e1_left=np.full(N, lane), e1_right=np.full(N, lane),
        cbf_left=np.full(N, lane), cbf_right=np.full(N, lane),
        box_lb=np.tile([-0.8, 0.0], (N, 1)), box_ub=np.tile([0.8, 90.0], (N, 1)))


def x0(e1=0.0, e2=0.0, v=20.0, delta=0.0):
    return np.array([e1, 0.0, e2, 0.0, v, 10.0, delta])


def dyn_residual(d: QPData, X, U):
    pred = np.einsum("kij,kj->ki", d.A, X[:-1]) + np.einsum("kij,kj->ki", d.B, U) + d.c
    return np.abs(X[1:] - pred).max()


def test_regulates_lateral_offset_and_respects_hard_constraints():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=1.0))
    sol = mpc.solve(d)
    assert sol.ok and sol.status is SolverStatus.OSQP_SOLVED and sol.message == "solved"
    X, U = sol.x, sol.u
    assert np.allclose(X[0], d.x_init, atol=1e-3)
    assert dyn_residual(d, X, U) < 1e-2
    assert abs(X[-1, I.E1]) < 0.5 * abs(X[0, I.E1])
    tol = 1e-3
    assert np.all(U >= d.u_lb - tol) and np.all(U <= d.u_ub + tol)
    dU = np.diff(np.vstack([d.u_prev, U]), axis=0)
    assert np.all(np.abs(dU) <= d.du_max + tol)
    assert np.all(np.abs(U[:, 0] - X[:-1, I.DELTA]) <= d.steer_lag_max + tol)
    assert sol.soft_active == 0 and sol.slack_max < 1e-3


def test_curvature_needs_steering_in_the_turning_direction():
    mpc = TubeMPC(CFG)
    sol = mpc.solve(make_data(CFG, x0(), kappa=0.02))
    assert sol.ok
    assert sol.u[-5:, 0].mean() > 0.02          # left turn -> positive steering
    assert np.all(np.abs(sol.x[:, I.E1]) < 0.5)


def test_tight_lane_uses_slack_and_reports_it():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=1.5), lane=0.2)
    sol = mpc.solve(d)
    assert sol.ok
    assert sol.soft_active > 0 and sol.slack_max > 0.1


def test_primal_infeasible_hard_box_is_reported_not_raised():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e2=0.6))
    d.box_ub[:, 0] = 0.05
    d.box_lb[:, 0] = -0.05
    sol = mpc.solve(d)
    assert not sol.ok and sol.infeasible and sol.status is SolverStatus.OSQP_PRIMAL_INFEASIBLE
    assert sol.x is None and sol.u is None


def test_iteration_limit_and_bad_data_fail_cleanly():
    mpc = TubeMPC(replace(CFG, max_iter=1))
    assert not mpc.solve(make_data(CFG, x0(e1=1.0))).ok
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0())
    d.c[3, 1] = np.nan
    assert mpc.solve(d).status is QPRefusal.NON_FINITE_DATA
    d = make_data(CFG, x0())
    d.u_lb[0, 0] = 1.0
    assert mpc.solve(d).status is QPRefusal.EMPTY_BOUNDS
    d = make_data(CFG, x0())
    d.e1_left[2] = -np.inf  # an upper bound of -inf: OSQP would reject the update silently
    assert mpc.solve(d).status is QPRefusal.EMPTY_BOUNDS
    d = make_data(CFG, x0())
    d.x_init[5] = 3e30  # a diverged state (e.g. s after a spin): refused, not sent to OSQP
    assert mpc.solve(d).status is QPRefusal.NON_FINITE_DATA
    with pytest.raises(ConfigError):
        mpc.solve(replace(make_data(CFG, x0()), A=np.zeros((3, 7, 7))))


def test_extra_rows_are_enforced_and_pattern_is_fixed():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=1.0))
    sol0 = mpc.solve(d)
    assert sol0.ok and sol0.x[-1, I.E1] < 0.4
    ea = np.zeros((CFG.N, CFG.max_extra_rows, 7))
    eb = np.full((CFG.N, CFG.max_extra_rows), np.inf)
    ea[:, 0, I.E1] = -1.0                    # -e1 <= -0.6  i.e. stay left of 0.6 m
    eb[:, 0] = -0.6
    d.extra_A, d.extra_b = ea, eb
    sol = mpc.solve(d, sol0.x, sol0.u)
    assert sol.ok
    assert np.all(sol.x[1:, I.E1] >= 0.6 - 5e-3)
    # the constraint matrix rebuilt from (Ax, fixed indices) evaluates the rows exactly
    Ax = mpc.matrices(d)[0]
    A = sp.csc_matrix((Ax, mpc._A_indices, mpc._A_indptr), shape=(mpc.m, mpc.n))
    z = np.concatenate([sol.x.ravel(), sol.u.ravel(), np.zeros(mpc.n - mpc.ose)])
    r = A @ z
    dyn = r[mpc.r_dyn:mpc.r_init].reshape(CFG.N, 7)
    assert np.allclose(dyn, d.c, atol=1e-2)
    assert np.allclose(r[mpc.r_extra:mpc.r_extra + CFG.max_extra_rows * CFG.N:2],
                       -sol.x[1:, I.E1])


def test_lane_cbf_row_limits_the_approach_speed():
    """(ë1 + λė1 + λ²e1)/λ² ≤ L_l: with a target beyond the lane the nominal stays inside."""
    cfg = replace(CFG, N=30)
    mpc = TubeMPC(cfg)
    d = make_data(cfg, x0())
    d.x_ref[:, I.E1] = 3.0                   # attracted 3 m left, lane edge at 1 m
    d.e1_left[:] = 1.0
    d.cbf_left[:] = 1.0
    sol = mpc.solve(d)
    assert sol.ok
    X = sol.x
    lam = cfg.cbf_lambda
    h = X[:-1, I.E1] + (lam - 1 / cfg.dt) / lam**2 * X[:-1, I.DE1] + X[1:, I.DE1] / (cfg.dt * lam**2)
    assert np.all(h <= 1.0 + 1e-2 + sol.slack_max)
    assert X[:, I.E1].max() <= 1.0 + 1e-2 + sol.slack_max
    assert X[-1, I.E1] > 0.5


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(e1=st.floats(-2.0, 2.0), e2=st.floats(-0.1, 0.1), v=st.floats(5.0, 60.0),
       ay=st.floats(-10.0, 10.0), dmax=st.floats(0.1, 0.4))
def test_random_cycles_satisfy_dynamics_and_input_bounds(e1, e2, v, ay, dmax):
    """Cold starts over drivable cases (lateral acceleration |v² κ| ≤ 10 m/s²)."""
    kappa = float(np.clip(ay / v**2, -0.02, 0.02))
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=e1, e2=e2, v=v), v=v, kappa=kappa, dmax=dmax)
    sol = mpc.solve(d)
    assert sol.ok, sol.status
    assert dyn_residual(d, sol.x, sol.u) < 2e-2
    # OSQP stops at eps_abs + eps_rel * max|Ax| (1e-4 each; s at the horizon's end the
    # largest): bounds hold to a few 1e-3 rad (2.35e-3 at v = 47 m/s, e1 = 1.69 m, found by
    # hypothesis; the same at 77d344a)
    assert np.all(np.abs(sol.u[:, 0]) <= dmax + 3e-3)
    assert np.all(np.abs(sol.u[:, 1]) <= 1.0 + 1e-3)


def test_config_validation():
    with pytest.raises(ConfigError):
        MPCConfig(N=1)
    with pytest.raises(ConfigError):
        MPCConfig(dt=0.0)
    with pytest.raises(ConfigError):
        MPCConfig(Q=(1.0,) * 6)


def test_config_validation_of_solver_and_pattern_options():
    with pytest.raises(ConfigError):
        MPCConfig(scaling=-1)
    with pytest.raises(ConfigError):
        MPCConfig(rho=0.0)
    with pytest.raises(ConfigError):
        MPCConfig(soft_tol=-1e-3)
    with pytest.raises(ConfigError):
        MPCConfig(check_termination=0)
    with pytest.raises(ConfigError):
        MPCConfig(extra_states=(I.E1, 7))
    with pytest.raises(ConfigError):
        MPCConfig(extra_states=(I.S, I.S))


def test_updates_reach_the_solver_like_a_fresh_public_osqp_setup():
    """Every cycle's data (vectors and Ax) must reach OSQP: a warm TubeMPC sequence gives the
    solutions of fresh setups of the same matrices through osqp's public API."""
    import osqp

    cfg = replace(CFG, eps_abs=1e-8, eps_rel=1e-8, max_iter=20000)
    mpc = TubeMPC(cfg)
    for e1, v, kappa in ((1.0, 20.0, 0.0), (-0.5, 35.0, 0.01), (0.3, 10.0, -0.02)):
        d = make_data(cfg, x0(e1=e1, v=v), v=v, kappa=kappa)
        sol = mpc.solve(d, np.tile(d.x_init, (cfg.N + 1, 1)), np.zeros((cfg.N, 2)), warm_shift=1)
        Ax, q, lo, hi = mpc.matrices(d)
        ref = osqp.OSQP()
        ref.setup(mpc._P, q, sp.csc_matrix((Ax, mpc._A_indices, mpc._A_indptr),
                                           shape=(mpc.m, mpc.n)),
                  lo, hi, verbose=False, polishing=False, eps_abs=1e-8, eps_rel=1e-8,
                  max_iter=20000)
        z = ref.solve(raise_error=False).x
        assert sol.ok
        assert np.abs(sol.u - z[mpc.ou:mpc.ose].reshape(-1, 2)).max() < 1e-4
        assert np.abs(sol.x - z[:mpc.ou].reshape(-1, 7)).max() < 1e-3


def test_the_qp_is_the_same_wherever_the_car_is_on_the_lap():
    """OSQP's stopping rule is relative to the largest |Ax|: in absolute progress that is the
    distance from the start line. Posed relative to the start, the QP at s = 5 km is the QP at
    s = 10 m moved along s: same commands, iterations and slacks, a plan shifted by 4990 m —
    also through the s-dependent data (an extra row s ≤ b, a weighted s reference) and an A_k
    whose other rows depend on s."""
    cfg = replace(CFG, Q=CFG.Q[:5] + (0.01,) + CFG.Q[6:])
    base = make_data(cfg, x0(e1=1.0))
    base.A[:, I.DE1, I.S] = 1e-4
    base.x_ref[:, I.S] = base.x_init[I.S] + 20.0 * cfg.dt * np.arange(cfg.N + 1)
    ea = np.zeros((cfg.N, cfg.max_extra_rows, 7))
    eb = np.full((cfg.N, cfg.max_extra_rows), np.inf)
    ea[:, 0, I.S], eb[:, 0] = 1.0, base.x_init[I.S] + 18.0   # 18 m in 1 s
    base.extra_A, base.extra_b = ea, eb
    shift = 4990.0
    far = replace(base, x_init=base.x_init + shift * np.eye(7)[I.S],
                  x_ref=base.x_ref + shift * np.eye(7)[I.S],
                  c=base.c + shift * (np.eye(7)[I.S] - base.A[:, :, I.S]), extra_b=eb + shift)
    near_sol, far_sol = TubeMPC(cfg).solve(base), TubeMPC(cfg).solve(far)
    assert near_sol.ok and far_sol.ok and near_sol.x[:, I.S].max() < base.x_init[I.S] + 18.05
    assert far_sol.iterations == near_sol.iterations
    np.testing.assert_allclose(far_sol.u, near_sol.u, atol=1e-9)
    np.testing.assert_allclose(far_sol.x[:, I.S] - shift, near_sol.x[:, I.S], atol=1e-9)
    np.testing.assert_allclose(far_sol.x[:, :I.S], near_sol.x[:, :I.S], atol=1e-9)
    assert far_sol.slack_max == pytest.approx(near_sol.slack_max, abs=1e-9)


def test_dual_warm_shift_moves_each_step_block_and_keeps_the_solution():
    mpc = TubeMPC(CFG)
    N = CFG.N
    idx = mpc._dual_shift_map(2)
    k = np.arange(N)
    src = np.minimum(k + 2, N - 1)
    assert np.array_equal(idx[mpc.r_dyn + 7 * k + 3], mpc.r_dyn + 7 * src + 3)
    assert np.array_equal(idx[mpc.r_e1 + 2 * k + 1], mpc.r_e1 + 2 * src + 1)
    assert np.array_equal(idx[mpc.r_slack + N + k], mpc.r_slack + N + src)
    assert np.array_equal(idx[mpc.r_init:mpc.r_init + 7], np.arange(mpc.r_init, mpc.r_init + 7))
    assert np.array_equal(np.sort(np.unique(idx)), np.unique(idx))   # rows map to rows
    # a receding-horizon step: next problem starts at the predicted state x̄_1
    d0 = make_data(CFG, x0(e1=1.0))
    first = mpc.solve(d0)
    x1 = first.x[1]
    d1 = make_data(CFG, x1, v=20.0)
    X = np.vstack([first.x[1:], first.x[-1:]])
    U = np.vstack([first.u[1:], first.u[-1:]])
    warm = mpc.solve(d1, X, U, warm_shift=1)
    cold = TubeMPC(CFG).solve(d1)
    assert warm.ok and cold.ok      # same optimum to OSQP's tolerance (the pedal is weakly
    du = np.abs(warm.u - cold.u).max(axis=0)    # weighted: loosest component)
    assert du[0] < 1e-3 and du[1] < 2e-2
    with pytest.raises(ConfigError):
        mpc.solve(d1, X, U, warm_shift=-1)


def test_extra_rows_may_weigh_only_the_configured_states():
    d = make_data(CFG, x0(e1=1.0))
    ea = np.zeros((CFG.N, CFG.max_extra_rows, 7))
    eb = np.full((CFG.N, CFG.max_extra_rows), np.inf)
    ea[:, 0, I.DE1] = 1.0            # ė1 <= -0.05: not in the default pattern (e1, s)
    eb[:, 0] = -0.05
    d.extra_A, d.extra_b = ea, eb
    with pytest.raises(ConfigError, match="extra_states"):
        TubeMPC(CFG).solve(d)
    sol = TubeMPC(replace(CFG, extra_states=tuple(range(7)))).solve(d)
    assert sol.ok and np.all(sol.x[1:, I.DE1] <= -0.05 + 5e-3)


def _dense(mpc: TubeMPC, Ax) -> np.ndarray:
    return sp.csc_matrix((Ax, mpc._A_indices, mpc._A_indptr), shape=(mpc.m, mpc.n)).toarray()


def test_assembled_rows_reproduce_the_data_on_a_consistent_trajectory():
    """A z that follows the LTV dynamics from x_init makes the equality rows exact, and the
    cost's linear part is −2 Q x_ref (−2 Q_N x_ref,N; −2 R_Δ u_prev), whatever the data."""
    rng = np.random.default_rng(4)
    mpc = TubeMPC(CFG)
    N = CFG.N
    d = make_data(CFG, x0(e1=0.3, v=25.0), v=25.0, kappa=0.01)
    d.A = d.A + rng.normal(0.0, 1e-3, d.A.shape)
    d.B = d.B + rng.normal(0.0, 1e-3, d.B.shape)
    d.x_ref = rng.normal(size=(N + 1, 7))
    d.u_prev = rng.normal(size=2)
    Ax, q, lo, hi = mpc.matrices(d)
    U = rng.normal(0.0, 0.1, (N, 2))
    X = [d.x_init]
    for k in range(N):
        X.append(d.A[k] @ X[-1] + d.B[k] @ U[k] + d.c[k])
    z = np.zeros(mpc.n)
    z[:mpc.ou], z[mpc.ou:mpc.ose] = np.ravel(X), U.ravel()
    r = _dense(mpc, Ax) @ z
    eq = slice(mpc.r_dyn, mpc.r_init + 7)
    np.testing.assert_array_equal(lo[eq], hi[eq])
    np.testing.assert_allclose(r[eq], lo[eq], atol=1e-9)
    np.testing.assert_allclose(r[mpc.r_u:mpc.r_u + 2 * N], U.ravel(), atol=1e-15)
    rate = r[mpc.r_rate:mpc.r_rate + 2 * N].reshape(N, 2)
    np.testing.assert_allclose(rate, np.diff(np.vstack([np.zeros(2), U]), axis=0), atol=1e-15)
    np.testing.assert_allclose(lo[mpc.r_rate:mpc.r_rate + 2], d.u_prev - d.du_max)
    Q = np.asarray(CFG.Q)
    np.testing.assert_allclose(q[:mpc.ou - 7].reshape(N, 7), -2.0 * Q * d.x_ref[:N])
    np.testing.assert_allclose(q[mpc.ou - 7:mpc.ou], -2.0 * CFG.terminal_weight() @ d.x_ref[N])
    np.testing.assert_allclose(q[mpc.ou:mpc.ou + 2], -2.0 * np.asarray(CFG.R_rate) * d.u_prev)


def test_matrices_returns_new_arrays_every_call():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=0.5))
    first = [a.copy() for a in mpc.matrices(d)]
    for a in mpc.matrices(d):
        a[:] = np.nan                                 # the caller may scribble on them
    assert mpc.solve(d).ok                            # solve clips its own bounds in place
    for a, b in zip(first, mpc.matrices(d)):
        np.testing.assert_array_equal(a, b)


def test_bound_checks_tell_infinite_from_non_finite():
    mpc = TubeMPC(CFG)
    d = make_data(CFG, x0(e1=0.5))
    d.extra_A = np.zeros((CFG.N, CFG.max_extra_rows, 7))
    d.extra_b = np.full((CFG.N, CFG.max_extra_rows), np.inf)   # unused rows: fine
    assert mpc.solve(d).ok
    d.extra_b[3, 1] = np.nan
    assert mpc.solve(d).status is QPRefusal.NON_FINITE_DATA
    d = make_data(CFG, x0())
    d.box_lb[:, 1] = -np.inf                                  # one-sided box: fine
    assert mpc.solve(d).ok
    d.box_lb[4, 1] = np.inf
    assert mpc.solve(d).status is QPRefusal.EMPTY_BOUNDS
    d = make_data(CFG, x0())
    d.x_ref[7, 4] = 2e20                                      # huge cost term
    assert mpc.solve(d).status is QPRefusal.NON_FINITE_DATA
    d = make_data(CFG, x0())
    d.B[2, 1, 0] = -np.inf
    assert mpc.solve(d).status is QPRefusal.NON_FINITE_DATA


def test_dynamics_pattern_leaves_the_structural_zeros_out_with_the_same_solution():
    from dartmpc.control.model.dynamics import DYNAMICS_PATTERN, discretize_batch

    cfg = replace(CFG, eps_abs=1e-8, eps_rel=1e-8, max_iter=20000)
    N = cfg.N
    d = make_data(cfg, x0(e1=0.8, v=25.0), v=25.0, kappa=0.01)
    X = np.tile(d.x_init, (N, 1))
    X[:, I.S] += 25.0 * cfg.dt * np.arange(N)
    d.A, d.B, d.c = discretize_batch(X, np.zeros((N, 2)), np.full(N, 0.01), P, cfg.dt)
    dense = TubeMPC(cfg)
    sparse = TubeMPC(replace(cfg, dynamics_pattern=DYNAMICS_PATTERN))
    left_out = 7 * 9 - int(np.sum(DYNAMICS_PATTERN))     # entries of [A_k | B_k] dropped
    assert sparse.matrices(d)[0].size == dense.matrices(d)[0].size - N * left_out
    a, b = dense.solve(d), sparse.solve(d)
    assert a.ok and b.ok
    np.testing.assert_allclose(b.u, a.u, atol=1e-6)
    np.testing.assert_allclose(b.x, a.x, atol=1e-5)
    d.A[3, I.VX, I.E2] = 1e-3                      # an entry the pattern leaves out
    with pytest.raises(ConfigError, match="dynamics_pattern"):
        sparse.solve(d)
    d.A[3, I.VX, I.E2] = np.nan
    assert sparse.solve(d).status is QPRefusal.NON_FINITE_DATA
    with pytest.raises(ConfigError, match="dynamics_pattern"):
        MPCConfig(dynamics_pattern=((1,) * 9,) * 6)



def test_public_osqp_path_gives_the_fast_paths_solves():
    """The guarded fast path (OSQP's compiled solver object) and OSQP's public update /
    warm_start / solve pass the solver the same numbers: equal solutions and statuses over a
    warm-started sequence of cycles, an infeasible one included."""
    fast, public = TubeMPC(CFG), TubeMPC(CFG, fast_path=False)
    assert not public._osqp.fast
    assert fast._osqp.fast                 # the osqp of the pinned range
    warm = (None, None)
    for k, e1 in enumerate((1.0, 0.6, 0.3, 0.1)):
        d = make_data(CFG, x0(e1=e1), kappa=0.005 * k)
        a, b = fast.solve(d, *warm, warm_shift=1), public.solve(d, *warm, warm_shift=1)
        assert a.status is b.status is SolverStatus.OSQP_SOLVED
        assert a.iterations == b.iterations
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.x, b.x)
        warm = (a.x, a.u)
    d = make_data(CFG, x0(e2=0.6))
    d.box_ub[:, 0], d.box_lb[:, 0] = 0.05, -0.05
    a, b = fast.solve(d), public.solve(d)
    assert a.infeasible and b.infeasible and a.status is b.status and a.message == b.message


def test_stage_weights_scale_the_state_cost_per_step():
    """``stage_weights`` None is all ones (the same QP); factors scale Q at x_k (and Q_N at
    x_N) in both the quadratic and the linear part; a wrong length or a negative factor is a
    ConfigError."""
    d = make_data(CFG, x0(e1=0.5))
    base, ones = TubeMPC(CFG), TubeMPC(replace(CFG, stage_weights=(1.0,) * (CFG.N + 1)))
    assert (base._P != ones._P).nnz == 0
    np.testing.assert_array_equal(base.matrices(d)[1], ones.matrices(d)[1])
    w = tuple(0.5 ** k for k in range(CFG.N + 1))
    half = TubeMPC(replace(CFG, stage_weights=w))
    P0, P1 = base._P.toarray(), half._P.toarray()
    for k in (0, 3, CFG.N):
        s = base._xi(k, 0)
        np.testing.assert_allclose(P1[s:s + 7, s:s + 7], w[k] * P0[s:s + 7, s:s + 7])
    q0, q1 = base.matrices(d)[1], half.matrices(d)[1]
    s = base._xi(3, 0)
    np.testing.assert_allclose(q1[s:s + 7], w[3] * q0[s:s + 7])
    for bad in ((1.0,) * CFG.N, (1.0,) * CFG.N + (-0.1,)):
        with pytest.raises(ConfigError, match="stage_weights"):
            replace(CFG, stage_weights=bad)


def _both_data_paths(mpc: TubeMPC, d: QPData):
    """(compiled, numpy) results of the QP data of ``d``: (Ax, q, lh, s0, refusal) or the
    ConfigError's message."""
    from dartmpc.control.model.dynamics import compiled_qp_vectors

    out = []
    for run in (lambda: mpc._compiled_data(compiled_qp_vectors(), d),
                lambda: mpc._numpy_data(d)):
        try:
            out.append(run())
        except ConfigError as exc:
            out.append(str(exc))
    return out


@pytest.mark.parametrize("s0", [0.0, 10.0, 4321.5, 3e20])
def test_compiled_qp_data_are_the_numpy_ones(s0):
    """The compiled QP data of a cycle (numba; progress relative to the start, assembly and
    the checks before OSQP in one call) equal the numpy path's bit for bit: with and without
    extra rows, anywhere on the lap (and with a diverged s, which is not translated), s in the
    state box, and on data the checks refuse (NaN, huge, empty bounds, left-out entries)."""
    pytest.importorskip("numba")
    from dartmpc.control.model.dynamics import DYNAMICS_PATTERN, discretize_batch

    rng = np.random.default_rng(int(s0) % 1000)
    cfgs = (CFG, replace(CFG, max_extra_rows=0, dynamics_pattern=DYNAMICS_PATTERN),
            replace(CFG, box_states=(I.E2, I.S), dynamics_pattern=DYNAMICS_PATTERN))
    for cfg in cfgs:
        mpc = TubeMPC(cfg)
        N, M = cfg.N, cfg.max_extra_rows
        d = make_data(cfg, x0(e1=0.3, v=25.0), v=25.0, kappa=0.01)
        if cfg.dynamics_pattern is not None:   # exact structural zeros
            X = np.tile(d.x_init, (N, 1))
            X[:, I.S] += 25.0 * cfg.dt * np.arange(N)
            d.A, d.B, d.c = discretize_batch(X, np.zeros((N, 2)), np.full(N, 0.01), P, cfg.dt)
        d.x_init = d.x_init.copy()
        d.x_init[I.S] = s0
        d.x_ref = d.x_ref + rng.normal(size=d.x_ref.shape)
        d.c = d.c + rng.normal(size=d.c.shape) * 1e-3
        d.u_prev = rng.normal(size=2) * 0.1
        if M:
            d.extra_A = np.zeros((N, M, 7))
            d.extra_A[:, :, [I.E1, I.S]] = rng.normal(size=(N, M, 2))
            d.extra_b = rng.normal(size=(N, M)) + 5.0
        cases = [d, replace(d, extra_A=None, extra_b=None)]
        bad = replace(d, e1_left=d.e1_left.copy())
        bad.e1_left[3] = np.nan
        cases.append(bad)
        bad = replace(d, x_ref=d.x_ref.copy())
        bad.x_ref[4, I.VX] = 2e20
        cases.append(bad)
        bad = replace(d, box_lb=d.box_lb.copy())
        bad.box_lb[5, 0] = np.inf
        cases.append(bad)
        bad = replace(d, u_lb=d.u_lb.copy())
        bad.u_lb[2, 1] = 5.0                             # above its upper bound
        cases.append(bad)
        if cfg.dynamics_pattern is not None:
            for value in (1e-3, np.nan):
                bad = replace(d, A=d.A.copy(), B=d.B.copy())
                bad.A[3, I.VX, I.E2] = value             # left out of the pattern
                cases.append(bad)
        for case in cases:
            got, want = _both_data_paths(mpc, case)
            if isinstance(want, str):
                assert got == want
                continue
            for a, b in zip(got, want, strict=True):
                if isinstance(b, np.ndarray):
                    np.testing.assert_array_equal(a, b)
                else:
                    assert a == b


def test_set_rate_weight_solves_as_a_qp_built_with_that_weight():
    """Plan B's guard changes the steering-rate weight with speed (docs/tuning.md, "Plan B at
    top speed") on one set-up QP: its cost, solution and iterations are those of a QP built
    with the new weight, back and forth."""
    d = make_data(CFG, x0(e1=1.0, e2=0.05))
    d = replace(d, u_prev=np.array([0.05, 0.2]))
    chain = TubeMPC(CFG)   # one QP re-weighted back and forth
    for Rd in ((10.0, 0.01), (100.0, 1.0), (0.0, 0.5), CFG.R_rate):
        built, moved = TubeMPC(replace(CFG, R_rate=Rd)), TubeMPC(CFG)
        moved.set_rate_weight(Rd)
        chain.set_rate_weight(Rd)
        chain.reset_warm_start()
        chain._prob.update_settings(rho=CFG.rho)   # OSQP's adapted rho is the last solve's
        assert moved.rate_weight == chain.rate_weight == Rd
        assert abs(moved._P - built._P).max() < 1e-12 and abs(chain._P - built._P).max() < 1e-12
        zx, zu = np.zeros((CFG.N + 1, 7)), np.zeros((CFG.N, 2))   # the same start
        a, b, c = (q.solve(d, zx, zu) for q in (built, moved, chain))
        assert a.ok and b.ok and c.ok
        for other in (b, c):
            assert other.iterations == a.iterations
            assert np.abs(a.u - other.u).max() < 1e-9
            assert abs(a.objective - other.objective) < 1e-9 * abs(a.objective)
    # a different weight moves the plan: the steering's squared changes shrink under a stiffer one
    soft, stiff = TubeMPC(CFG), TubeMPC(CFG)
    soft.set_rate_weight((1.0, 1.0))
    stiff.set_rate_weight((1000.0, 1.0))
    du2 = [float((np.diff(np.r_[0.05, q.solve(d).u[:, 0]]) ** 2).sum()) for q in (soft, stiff)]
    assert du2[1] < 0.5 * du2[0]


def test_set_rate_weight_rejects_bad_weights():
    mpc = TubeMPC(replace(CFG, R_rate=(100.0, 0.0)))
    for bad in ((-1.0, 0.0), (float("nan"), 0.0), (1.0,), (10.0, 1.0)):
        with pytest.raises(ConfigError):
            mpc.set_rate_weight(bad)
    assert mpc.rate_weight == (100.0, 0.0)
