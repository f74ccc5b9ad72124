"""Controller error-state model: Jacobians, discretisation, rollout, plant consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fakes import fd_jacobians
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    ControllerParams,
    _f_scalar,
    discretize,
    discretize_batch,
    f,
    jacobians,
    linearize_horizon,
    rollout,
    state_from_plant,
)
from dartmpc.errors import ConfigError

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=175600.0, Cr=195600.0,
                     K_delta=11.0, K_p=7.56, K_f=0.0566, delta_max=0.4, delta_rate_max=1.2,
                     width=2.0, length=4.6)

finite = {"allow_nan": False, "allow_infinity": False}
states = st.tuples(
    st.floats(-3, 3, **finite), st.floats(-3, 3, **finite), st.floats(-0.5, 0.5, **finite),
    st.floats(-1, 1, **finite), st.floats(2, 80, **finite), st.floats(0, 5000, **finite),
    st.floats(-0.4, 0.4, **finite))
inputs = st.tuples(st.floats(-0.4, 0.4, **finite), st.floats(-1, 1, **finite))
curv = st.floats(-0.05, 0.05, **finite)


@settings(max_examples=150, deadline=None)
@given(states, inputs, curv)
def test_jacobians_match_central_differences(x, u, kappa):
    """The Jacobians generated from the declaration (sympy) are the derivatives of its
    right-hand side (central differences of the numpy instantiation)."""
    x, u = np.array(x), np.array(u)
    A, B = jacobians(x, u, kappa, P)
    Afd, Bfd = fd_jacobians(x, u, kappa, P)
    np.testing.assert_allclose(A, Afd, rtol=1e-6, atol=1e-6 * (1 + np.abs(Afd).max()))
    np.testing.assert_allclose(B, Bfd, rtol=1e-6, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(states, inputs, curv)
def test_scalar_fast_path_equals_vectorised_f(x, u, kappa):
    """The declaration's right-hand side instantiated on floats equals its numpy instance."""
    x, u = np.array(x), np.array(u)
    np.testing.assert_allclose(_f_scalar(x, u[0], u[1], kappa, P), f(x, u, kappa, P),
                               rtol=1e-13, atol=1e-12)


def test_f_broadcasts_and_has_the_documented_structure():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(5, MODEL.nx))
    X[:, MODEL.index.VX] = 20.0
    U = rng.normal(size=(5, MODEL.nu)) * 0.1
    out = f(X, U, 0.01, P)
    assert out.shape == (5, MODEL.nx)
    for k in range(5):
        np.testing.assert_allclose(out[k], f(X[k], U[k], 0.01, P))
    # the δ_a term acts on the yaw row (the paper's printed matrix drops it)
    A, _ = jacobians(X[0], U[0], 0.0, P)
    assert A[MODEL.index.DE2, MODEL.index.DELTA] == pytest.approx(P.Cf * P.lf / P.Iz)
    assert A[MODEL.index.DE1, MODEL.index.DELTA] == pytest.approx(P.Cf / P.m)
    # ṡ includes 1/(1 − κ e1): on the inside of a left turn (e1 > 0, κ > 0) s advances faster
    x = np.zeros(MODEL.nx)
    x[MODEL.index.VX], x[MODEL.index.E1] = 20.0, 2.0
    assert f(x, np.zeros(2), 0.02, P)[MODEL.index.S] == pytest.approx(20.0 / (1 - 0.04))


def test_steady_state_cornering_on_the_reference_is_an_equilibrium_of_the_lateral_rows():
    # at δ_a = δ_ss the lateral rows balance the road's yaw rate with a constant e2
    v, kappa = 25.0, 0.01
    x = np.zeros(MODEL.nx)
    x[MODEL.index.VX] = v
    A, _ = jacobians(x, np.zeros(2), kappa, P)
    lat = [MODEL.index.DE1, MODEL.index.DE2]
    M = A[np.ix_(lat, [MODEL.index.E2, MODEL.index.DELTA])]
    rhs = -f(x, np.zeros(2), kappa, P)[lat]
    e2, da = np.linalg.solve(M, rhs)
    x[MODEL.index.E2], x[MODEL.index.DELTA] = e2, da
    assert np.abs(f(x, np.array([da, 0.0]), kappa, P)[lat]).max() < 1e-9
    L = P.lf + P.lr
    assert da == pytest.approx(L * kappa, rel=0.15)  # near-neutral steer car: δ ≈ L κ


def test_zoh_discretisation_matches_fine_integration_of_the_linearisation():
    rng = np.random.default_rng(1)
    for _ in range(5):
        xb = np.array([0.3, 0.2, 0.02, -0.05, rng.uniform(5, 60), 100.0, 0.02])
        ub = np.array([0.03, 0.2])
        kappa, dt = rng.uniform(-0.02, 0.02), 0.05
        A, B = jacobians(xb, ub, kappa, P)
        r = f(xb, ub, kappa, P) - A @ xb - B @ ub
        x0 = xb + rng.normal(size=MODEL.nx) * 0.05
        u = ub + rng.normal(size=MODEL.nu) * 0.02
        sol = solve_ivp(lambda t, x, A=A, B=B, u=u, r=r: A @ x + B @ u + r, (0, dt), x0, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        Ad, Bd, cd = discretize(xb, ub, kappa, P, dt)
        np.testing.assert_allclose(Ad @ x0 + Bd @ u + cd, sol.y[:, -1], rtol=1e-9, atol=1e-9)


def test_linearised_step_predicts_the_nonlinear_model_to_second_order():
    xb = np.array([0.2, 0.1, 0.01, 0.02, 30.0, 0.0, 0.01])
    ub = np.array([0.015, 0.1])
    Ad, Bd, cd = discretize(xb, ub, 0.005, P, 0.05)
    exact = rollout(xb, ub[None], 0.005, P, 0.05, max_step=0.001)[-1]
    # from the linearisation point itself only the drift within the step (v_x changes) remains
    np.testing.assert_allclose(Ad @ xb + Bd @ ub + cd, exact, atol=5e-5)
    for eps in (1e-2, 5e-3):
        dx = eps * np.array([1, 1, 0.1, 0.1, 1, 0, 0.1])
        err = np.abs(Ad @ (xb + dx) + Bd @ ub + cd
                     - rollout(xb + dx, ub[None], 0.005, P, 0.05, max_step=0.001)[-1]).max()
        assert err < 50 * eps**2


def test_rollout_fractional_duration_and_shapes():
    x0 = np.array([0.5, 0.0, 0.01, 0.0, 20.0, 0.0, 0.0])
    U = np.tile([0.02, 0.1], (10, 1))
    X = rollout(x0, U, 0.0, P, 0.05)
    assert X.shape == (11, MODEL.nx)
    Xd = rollout(x0, U, 0.0, P, 0.05, duration=0.137)
    assert Xd.shape == (4, MODEL.nx)
    np.testing.assert_allclose(Xd[:3], X[:3])
    # the fractional end state equals a fine integration to 0.137 s
    fine = rollout(x0, np.tile([0.02, 0.1], (137, 1)), 0.0, P, 0.001)
    np.testing.assert_allclose(Xd[-1], fine[-1], atol=2e-6)  # RK4 at h = 0.01 s vs 0.001 s
    with pytest.raises(ConfigError):
        rollout(x0, U, 0.0, P, 0.05, duration=0.6)


def test_rollout_with_curvature_function_and_linearize_horizon():
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0])
    U = np.tile([0.0, 0.1], (20, 1))
    kfn = lambda s: 0.01 * min(s / 20.0, 1.0)
    X = rollout(x0, U, kfn, P, 0.05)
    assert X[-1, MODEL.index.E1] < -0.05  # the reference turns left, the straight car falls right
    A, B, c, Xh = linearize_horizon(x0, U, kfn, P, 0.05, return_states=True)
    assert A.shape == (20, MODEL.nx, MODEL.nx) and B.shape == (20, MODEL.nx, MODEL.nu) and c.shape == (20, MODEL.nx)
    np.testing.assert_allclose(Xh, X)
    # with per-step curvature the LTV model reproduces the rollout up to linearisation error
    kseq = np.linspace(0.0, 0.01, 20)
    A, B, c, X = linearize_horizon(x0, U, kseq, P, 0.05, return_states=True)
    pred = np.einsum("kij,kj->ki", A, X[:-1]) + np.einsum("kij,kj->ki", B, U) + c
    np.testing.assert_allclose(pred, X[1:], atol=1e-4)


def test_params_validation_and_identification_mapping():
    d = {k: getattr(P, k) for k in P.__dataclass_fields__}
    assert ControllerParams.from_identification(d) == P
    assert ControllerParams.from_identification(d, K_p=5.0).K_p == 5.0
    d.pop("Cf")
    with pytest.raises(ConfigError, match="Cf"):
        ControllerParams.from_identification(d)
    with pytest.raises(ConfigError):
        ControllerParams(**{**{k: getattr(P, k) for k in P.__dataclass_fields__}, "m": -1.0})


class _Line:
    """Straight reference along +x (the Frenet interface state_from_plant needs)."""

    def to_frenet(self, xy):
        return xy[:, 0], xy[:, 1]

    def heading(self, s):
        return np.zeros_like(np.asarray(s, dtype=float))

    def curvature(self, s):
        return np.zeros_like(np.asarray(s, dtype=float))


def test_state_from_plant_on_a_straight_line():
    # PlantState layout: X, Y, PSI, VX, VY, R, DELTA
    ps = np.array([12.0, 0.7, 0.05, 20.0, 0.3, 0.02, 0.01])
    x = state_from_plant(ps, _Line())
    np.testing.assert_allclose(x, [0.7, 20 * math.sin(0.05) + 0.3 * math.cos(0.05), 0.05, 0.02,
                                   20.0, 12.0, 0.01])
    ps[2] = math.pi + 0.1  # heading error wraps into (-pi, pi]
    assert state_from_plant(ps, _Line())[MODEL.index.E2] == pytest.approx(-math.pi + 0.1)
    assert state_from_plant(ps, _Line(), kappa=0.01)[MODEL.index.DE2] == pytest.approx(0.02 - 0.2)


def test_linear_model_predicts_the_plant_half_second_response():
    """Small steering step at 20 m/s on a straight reference: e1, e2 after 0.5 s.

    Tolerance: 5 mm in e1 and 0.5 mrad in e2 (response ~10 cm / ~10 mrad at 0.5 s: < 5 %).
    """
    pytest.importorskip("dartmpc.vehicle.plant")
    from dartmpc.control.model.dynamics import ControllerParams as CP
    from dartmpc.vehicle import RACE_CAR, Plant, identify_all, initial_state

    p = CP.from_identification(identify_all(RACE_CAR))
    plant = Plant(RACE_CAR)
    dt, steps, step = 0.05, 10, 0.01
    ps = initial_state(v=20.0)
    x0 = state_from_plant(ps, _Line())
    u_ff = np.array([step, p.K_f * 20.0 / p.K_p])
    for _ in range(steps):
        ps = plant.advance(ps, (step, float(u_ff[1])), dt)
    x_plant = state_from_plant(ps, _Line())
    Ad, Bd, cd = discretize(x0, u_ff, 0.0, p, dt)
    x = x0
    for _ in range(steps):
        x = Ad @ x + Bd @ u_ff + cd
    assert abs(x_plant[MODEL.index.E1]) > 0.05  # the step did something
    assert x[MODEL.index.E1] == pytest.approx(x_plant[MODEL.index.E1], abs=5e-3)
    assert x[MODEL.index.E2] == pytest.approx(x_plant[MODEL.index.E2], abs=5e-4)


def _taylor_zoh(X, U, kap, dt, squarings=3, order=4):
    """Reference: the augmented matrix from ``jacobians`` and ``f − A x − B u``, its exponential
    by the plain Taylor sum and squaring (the algorithm ``discretize_batch`` reorganises)."""
    A, B = jacobians(X, U, kap, P)
    r = f(X, U, kap, P) - np.einsum("kij,kj->ki", A, X) - np.einsum("kij,kj->ki", B, U)
    M = np.zeros((len(X), MODEL.nx + MODEL.nu + 1, MODEL.nx + MODEL.nu + 1))
    M[:, :MODEL.nx, :MODEL.nx], M[:, :MODEL.nx, MODEL.nx:-1], M[:, :MODEL.nx, -1] = A, B, r
    Mh = M * (dt / 2**squarings)
    E, T = np.eye(MODEL.nx + MODEL.nu + 1) + Mh, Mh
    for j in range(2, order + 1):
        T = T @ Mh / j
        E = E + T
    for _ in range(squarings):
        E = E @ E
    return E[:, :MODEL.nx, :MODEL.nx], E[:, :MODEL.nx, MODEL.nx:-1], E[:, :MODEL.nx, -1]


@settings(max_examples=30, deadline=None)
@given(data=st.data(), n=st.integers(1, 12), dt=st.sampled_from([0.02, 0.05]))
def test_fast_batched_discretisation_is_the_taylor_zoh_including_the_floors(data, n, dt):
    """``discretize_batch`` (closed-form residual, Horner form) = the Taylor ZOH of the model's
    own Jacobians and residual, also where the speed floor (v_x < 1 m/s) or the ``1 − κ e1``
    floor switch Jacobian entries off; and ≈ ``discretize`` (expm) above walking speed."""
    X = np.array([data.draw(states) for _ in range(n)])
    slow = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    X[slow, MODEL.index.VX] = data.draw(st.floats(0.0, 1.5, **finite))
    U = np.array([data.draw(inputs) for _ in range(n)])
    kap = np.array([data.draw(st.one_of(curv, st.sampled_from([0.4, -0.4])))
                    for _ in range(n)])     # |κ| = 0.4 with |e1| up to 3 m: floor active
    got = discretize_batch(X, U, kap, P, dt)
    for a, b in zip(got, _taylor_zoh(X, U, kap, dt), strict=True):
        assert np.abs(a - b).max() <= 1e-11 * max(1.0, np.abs(b).max())
    # The truncated series departs from expm most at the slowest "fast" speed and the longest
    # step: 1.13e-5 (relative 1.03e-5) at v_x = 10 m/s, dt = 0.05 s, straight and centred
    # (found by hypothesis); 3e-5 bounds that with room, 1e-4 would hide a wrong term.
    fast = X[:, MODEL.index.VX] >= 10.0
    if fast.any():
        for a, b in zip(got, discretize(X[fast], U[fast], kap[fast], P, dt), strict=True):
            assert np.abs(a[fast] - b).max() <= 3e-5 * max(1.0, np.abs(b).max())


def test_fast_batched_discretisation_rejects_bad_dt():
    with pytest.raises(ConfigError):
        discretize_batch(np.zeros((2, MODEL.nx)), np.zeros((2, MODEL.nu)), np.zeros(2), P, 0.0)


@pytest.mark.parametrize("vx", [0.0, 0.3, 1.0, 1.5, 2.0, 3.0])
def test_batched_discretisation_near_a_standstill_matches_expm_with_the_rates_squarings(vx):
    """Below ~2.5 m/s (race car, 0.05 s) the lateral rates ~785/V 1/s outrun the Taylor
    polynomial after 3 squarings (at V_MIN its lateral block's spectral radius was 46, the
    exact one 1): :func:`zoh_squarings` raises the count there and leaves it at 3 above."""
    from fakes import race_car_params

    from dartmpc.control.model.dynamics import discretize_batch, zoh_squarings

    p = race_car_params()
    x = np.array([[0.4, 0.0, 0.04, 0.0, vx, 100.0, -0.17]])
    u = np.array([[-0.17, 0.5]])
    q = zoh_squarings(x[:, 4], p, 0.05)
    A, B, _ = discretize_batch(x, u, np.zeros(1), p, 0.05, squarings=q)
    Ae, Be, _ = discretize(x[0], u[0], 0.0, p, 0.05)
    np.testing.assert_allclose(A[0], Ae, atol=1e-3)
    np.testing.assert_allclose(B[0], Be, atol=1e-3)
    lat = [0, 1, 2, 3]
    assert max(abs(np.linalg.eigvals(A[0][np.ix_(lat, lat)]))) < 1.0 + 1e-6
    assert zoh_squarings([vx, 30.0], p, 0.05) == q    # the slowest step sets it
    assert zoh_squarings([30.0, 60.0], p, 0.05) == 3  # at speed: the default, same bits
    assert zoh_squarings([np.nan], p, 0.05) == zoh_squarings([0.0], p, 0.05)
