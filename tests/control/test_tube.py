"""Zonotope support functions, LQR, mRPI invariance, tube property, disturbance identification."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, rollout
from dartmpc.control.tube.robust import (
    TubeConfig,
    TubeSchedule,
    operating_point,
    support_hull,
    tighten_input,
    tighten_state,
)
from dartmpc.control.tube.zonotope import Zonotope, reduce_generators, support
from dartmpc.errors import ConfigError

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=175600.0, Cr=195600.0,
                     K_delta=11.0, K_p=7.56, K_f=0.0566, delta_max=0.4, delta_rate_max=1.2,
                     width=2.0, length=4.6)
# a disturbance box of the size identify_disturbance finds for the race car (dt = 0.05 s)
W = np.array([9.5e-4, 3.5e-2, 9.3e-4, 2.0e-2, 0.10, 2.5e-3, 1e-4])
DT = 0.05


@pytest.fixture(scope="module")
def schedule() -> TubeSchedule:
    return TubeSchedule.build(P, DT, W)


def unit_dirs(n, k, seed):
    D = np.random.default_rng(seed).standard_normal((k, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


gens = arrays(np.float64, st.tuples(st.integers(2, 3), st.integers(1, 5)),
              elements=st.floats(-5, 5, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(gens, st.integers(0, 10_000))
def test_support_equals_brute_force_over_vertices(G, seed):
    n, m = G.shape
    verts = np.array([G @ np.array(s) for s in itertools.product((-1, 1), repeat=m)])
    D = unit_dirs(n, 20, seed)
    np.testing.assert_allclose(support(G, D), (D @ verts.T).max(axis=1), atol=1e-9)
    box = Zonotope.box([1.0, 2.0, 3.0][:n], c=np.ones(n))
    np.testing.assert_allclose(box.support(D), D @ np.ones(n) + np.abs(D) @ [1, 2, 3][:n])


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, (4, 12), elements=st.floats(-3, 3, allow_nan=False)),
       st.integers(4, 11))
def test_girard_reduction_is_an_outer_approximation(G, k):
    R = reduce_generators(G, k)
    assert R.shape[1] <= k
    D = unit_dirs(4, 300, 0)
    assert np.all(support(R, D) >= support(G, D) - 1e-9)
    # the interval hull is preserved exactly
    np.testing.assert_allclose(np.abs(R).sum(axis=1), np.abs(G).sum(axis=1), atol=1e-9)


def test_lp_membership_agrees_with_the_generator_parametrisation():
    rng = np.random.default_rng(3)
    Z = Zonotope(np.array([1.0, -1.0, 0.5]), rng.normal(size=(3, 6)))
    inside = Z.c + (Z.G @ rng.uniform(-1, 1, (6, 40))).T
    assert Z.contains(inside).all()
    # push points just beyond the support in a direction: outside
    D = unit_dirs(3, 40, 4)
    outside = Z.c + D * (Z.support(D) - D @ Z.c + 1e-3)[:, None]
    assert not Z.contains(outside).any()


def test_lqr_closed_loop_is_stable_in_every_bin(schedule):
    for row in schedule.tubes:
        for t in row:
            assert np.max(np.abs(np.linalg.eigvals(t.A_K))) < 1.0
            assert t.K.shape == (2, MODEL.nx) and 0 < t.alpha <= 0.05 and t.s >= 1


def test_z_is_robustly_invariant_by_support_functions(schedule):
    D = unit_dirs(MODEL.nx, 5000, 7)
    D = np.vstack([D, np.eye(MODEL.nx), -np.eye(MODEL.nx)])
    for row in schedule.tubes:
        t = row[0]
        lhs = support(t.A_K @ t.G_full, D) + np.abs(D) @ t.W  # h(A_K Z ⊕ W)
        assert np.all(lhs <= support(t.G_full, D) * (1 + 1e-9))
        # the reduced Z used for tightening contains the invariant one
        assert np.all(support(t.G, D) >= support(t.G_full, D) - 1e-12)
        assert t.G.shape[1] <= TubeConfig().max_generators


def test_delay_sets_accumulated_disturbance_and_initial_set(schedule):
    t = schedule.at(30.0)
    D = unit_dirs(MODEL.nx, 3000, 8)
    F1 = t.accumulated_disturbance(1)
    np.testing.assert_allclose(F1, np.diag(t.W))
    F3 = t.accumulated_disturbance(3)
    assert F3.shape == (MODEL.nx, 3 * MODEL.nx)
    # initial set ⊕ accumulated disturbance ⊆ Z (so the initial set lies in Z ⊖ F_n)
    for n in (1, 3, 6):
        lhs = support(t.initial_set(n), D) + support(t.accumulated_disturbance(n), D)
        assert np.all(lhs <= support(t.G_full, D) * (1 + 1e-9))


def test_tightening_helpers(schedule):
    t = schedule.at(42.0)
    rows = np.array([[1.0, 0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0, 0]])
    b = np.array([3.0, 3.0])
    np.testing.assert_allclose(t.tighten_state(rows, b), b - support_hull(t.cover, rows))
    assert np.all(t.tighten_state(rows, b) < b)
    C = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    d = np.array([0.4, 0.4, 1.0, 1.0])
    dt_ = t.tighten_input(C, d)
    np.testing.assert_allclose(dt_, tighten_input(C, d, t.K, t.cover))
    assert np.all(dt_ > 0.5 * d)  # tightened input sets stay usable
    np.testing.assert_allclose(tighten_state(rows, b, t.G), b - support(t.G, rows))


def test_schedule_covers_neighbouring_bins_and_is_cached(schedule):
    D = unit_dirs(MODEL.nx, 2000, 9)
    tubes = [row[0] for row in schedule.tubes]
    for k in range(len(tubes) - 1):
        # Z_k inside the set used in bin k+1 (and vice versa)
        assert np.all(support(tubes[k].G, D) <= tubes[k + 1].support(D) + 1e-12)
        assert np.all(support(tubes[k + 1].G, D) <= tubes[k].support(D) + 1e-12)
    assert schedule.at(3.0) is tubes[0] and schedule.at(200.0) is tubes[-1]
    assert schedule.at(22.0).vx == 25.0
    assert TubeSchedule.build(P, DT, W) is schedule
    with pytest.raises(ConfigError):
        TubeSchedule.build(P, DT, np.ones(3))
    with pytest.raises(ConfigError):
        TubeSchedule.build(P, DT, np.where(np.arange(MODEL.nx) == 2, 0.0, W))


def test_curvature_classes():
    cfg = TubeConfig(speed_edges=(10.0, 30.0, 50.0), kappa_edges=(0.01,))
    sch = TubeSchedule.build(P, DT, W, cfg)
    assert sch.at(20.0, kappa=-0.02).kappa == 0.01 and sch.at(20.0).kappa == 0.005
    assert len(sch.at(20.0).cover) == 3  # own + speed neighbour + curvature neighbour


@pytest.mark.parametrize("v", [7.5, 72.5])
def test_tube_property_on_the_controller_model(schedule, v):
    """Nominal x̄ (nonlinear model, no disturbance, any nominal input ū — here a stabilising law
    plus excitation) vs actual x (model + w, w uniform in W, u = ū + K (x − x̄)): x − x̄ stays in
    the bin's Z (exact LP membership) at ≥ 99.9 % of the steps."""
    rng = np.random.default_rng(11)
    t = schedule.at(v)
    Zt = Zonotope(np.zeros(MODEL.nx), t.G)
    x_op, u_op = operating_point(v, P)
    x_bar = x_op.copy()
    x = x_bar.copy()
    errs = []
    for k in range(1000):
        x_op[MODEL.index.S] = x_bar[MODEL.index.S]
        u_bar = u_op + t.K @ (x_bar - x_op) + [0.003 * np.sin(0.05 * k), 0.05 * np.sin(0.02 * k)]
        u = u_bar + t.K @ (x - x_bar)
        x_bar = _step(x_bar, u_bar, 0.0)
        x = _step(x, u, 0.0) + rng.uniform(-W, W)
        errs.append(x - x_bar)
    inside = Zt.contains(np.array(errs[::2]), tol=1e-7)
    assert inside.mean() >= 0.999
    assert np.abs(np.array(errs)).max(axis=0).max() > 0  # the disturbance acted


def _step(x, u, kappa):
    """One MPC step of the nonlinear controller model (RK4)."""
    return rollout(x, u[None], kappa, P, DT)[-1]


@pytest.mark.slow
def test_identified_disturbance_box_on_the_race_car():
    from dartmpc.calibration.disturbance import identify_disturbance
    from dartmpc.vehicle import RACE_CAR, identify_all

    p = ControllerParams.from_identification(identify_all(RACE_CAR))
    fit = identify_disturbance(RACE_CAR, p, DT, np.random.default_rng(0))
    assert fit.W.shape == (MODEL.nx,) and np.all(fit.W > 0)
    assert np.all(fit.W_bins <= fit.W)
    assert fit.W[1] < 0.2 and fit.W[0] < 0.01  # lateral residuals small in the linear regime
    sch = TubeSchedule.build(p, DT, fit.W_bins)
    assert all(np.max(np.abs(np.linalg.eigvals(r[0].A_K))) < 1 for r in sch.tubes)


def test_identify_disturbance_quick_and_reproducible():
    from dartmpc.calibration.disturbance import identify_disturbance
    from dartmpc.vehicle import RACE_CAR

    kw = {"speed_edges": (15.0, 25.0), "seconds_per_bin": 3.0, "segment_s": 3.0}
    a = identify_disturbance(RACE_CAR, P, DT, np.random.default_rng(5), **kw)
    b = identify_disturbance(RACE_CAR, P, DT, np.random.default_rng(5), **kw)
    np.testing.assert_array_equal(a.W, b.W)
    assert a.n_samples == (60,)
    np.testing.assert_allclose(a.W, np.maximum(a.margin * a.quantile_abs[0], 1e-4))
    assert np.all(a.max_abs[0] >= a.quantile_abs[0])


def test_support_hull_is_the_stacked_maximum_to_the_bit():
    """Issue 19 (pa3med): the hull's support as a running elementwise maximum over the sets
    is ``np.max`` of the stacked supports bit for bit (one to four sets, row blocks of any
    shape, zero directions); an empty hull is refused as before."""
    from dartmpc.control.tube.robust import support_hull
    from dartmpc.control.tube.zonotope import support

    rng = np.random.default_rng(4)
    for n_sets in (1, 2, 3, 4):
        G = tuple(rng.normal(size=(7, int(rng.integers(1, 12)))) for _ in range(n_sets))
        for shape in ((7,), (5, 7), (30, 3, 7)):
            dirs = rng.normal(size=shape)
            dirs.reshape(-1, 7)[0] = 0.0
            want = np.max([support(g, dirs) for g in G], axis=0)
            got = support_hull(G, dirs)
            assert got.shape == want.shape and got.tobytes() == want.tobytes()
            assert support_hull(list(G), dirs).tobytes() == want.tobytes()
    with pytest.raises(ValueError):
        support_hull((), np.ones(7))
