"""Saturating (magic-formula) tyres in the controller model: forces, slopes, Jacobians, discretisation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import LIN_PARAMS, SAT_PARAMS, fd_jacobians
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.model.declaration import MODEL, TANGENT_FLOOR
from dartmpc.control.model.dynamics import (
    ControllerParams,
    _f_scalar,
    axle_force,
    discretize,
    discretize_batch,
    f,
    jacobians,
    slip_angles,
)
from dartmpc.errors import ConfigError

LIN, SAT = LIN_PARAMS, SAT_PARAMS


def _peak_slip(C0, D, shape):
    return np.tan(np.pi / (2 * shape)) * shape * D / C0
I = MODEL.index
finite = {"allow_nan": False, "allow_infinity": False}


def _state(e1, de1, e2, de2, vx, da):
    return np.array([e1, de1, e2, de2, vx, 100.0, da])


# states whose slip angles stay below the peak, where the slope is above its floor
sub_sliding = st.tuples(st.floats(-2, 2, **finite), st.floats(-0.5, 0.5, **finite),
                        st.floats(-0.03, 0.03, **finite), st.floats(-0.1, 0.1, **finite),
                        st.floats(15, 70, **finite), st.floats(-0.04, 0.04, **finite))


def test_magic_formula_peaks_at_D_and_its_slope_is_the_derivative():
    C0, D, shape = 1e5, 8000.0, 1.35
    a = np.linspace(-0.4, 0.4, 801)
    F, dF = axle_force(a, C0, D, shape)
    assert np.max(np.abs(F)) == pytest.approx(D, rel=1e-4)
    a_peak = _peak_slip(C0, D, shape)
    assert abs(a[np.argmax(F)] - a_peak) < 1e-3
    np.testing.assert_allclose(F, -F[::-1], atol=1e-9)            # odd
    h = 1e-7
    fd = (axle_force(a + h, C0, D, shape)[0] - axle_force(a - h, C0, D, shape)[0]) / (2 * h)
    above = fd > TANGENT_FLOOR * C0 * 1.01                         # where the floor is inactive
    assert above.sum() > 200
    np.testing.assert_allclose(dF[above], fd[above], rtol=1e-5)
    assert np.all(dF >= TANGENT_FLOOR * C0 - 1e-9)                # beyond the peak: the floor
    F0, dF0 = axle_force(np.array([1e-6]), C0, D, shape)           # zero slip: linear tyre
    assert F0[0] == pytest.approx(0.1, rel=1e-4) and dF0[0] == pytest.approx(C0, rel=1e-4)
    Fl, dFl = axle_force(a, C0, None)
    np.testing.assert_allclose(Fl, C0 * a)
    assert np.all(dFl == C0)


def test_slip_angles_reproduce_the_linear_models_force_terms():
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.normal(0, 1, 50), rng.normal(0, 1, 50), rng.normal(0, 0.05, 50),
                         rng.normal(0, 0.2, 50), rng.uniform(5, 60, 50), np.zeros(50),
                         rng.normal(0, 0.05, 50)])
    kap = rng.normal(0, 0.01, 50)
    af, ar = slip_angles(x[:, 1], x[:, 2], x[:, 3], x[:, 6], x[:, 4], kap, LIN)
    m = LIN.m
    lin = f(x, np.zeros((50, 2)), kap, LIN)[:, I.DE1]
    np.testing.assert_allclose((LIN.Cf * af + LIN.Cr * ar) / m - x[:, 4] ** 2 * kap, lin,
                               rtol=1e-12, atol=1e-9)
    # far below the peak the saturating model is the linear one
    small = x.copy()
    small[:, [1, 2, 3, 6]] *= 1e-5
    np.testing.assert_allclose(f(small, np.zeros((50, 2)), kap * 1e-5, SAT),
                               f(small, np.zeros((50, 2)), kap * 1e-5, LIN), rtol=1e-3, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(sub_sliding, st.floats(-0.005, 0.005, **finite))
def test_saturating_jacobians_match_central_differences(xs, kappa):
    x, u = _state(*xs), np.array([0.01, 0.2])
    A, B = jacobians(x, u, kappa, SAT)
    Afd, _ = fd_jacobians(x, u, kappa, SAT)
    np.testing.assert_allclose(A, Afd, rtol=1e-5, atol=1e-5 * (1 + np.abs(Afd).max()))
    np.testing.assert_array_equal(B, jacobians(x, u, kappa, LIN)[1])   # inputs act via δ_a
    np.testing.assert_allclose(_f_scalar(x, u[0], u[1], kappa, SAT), f(x, u, kappa, SAT),
                               rtol=1e-12, atol=1e-9)


def test_fast_discretisation_equals_the_exact_zoh_with_saturating_tyres():
    rng = np.random.default_rng(5)
    n = 30
    X = np.column_stack([rng.normal(0, 1, n), rng.normal(0, 1, n), rng.normal(0, 0.05, n),
                         rng.normal(0, 0.3, n), rng.uniform(10, 60, n), rng.uniform(0, 500, n),
                         rng.normal(0, 0.08, n)])   # includes slid axles (beyond 3 D / C)
    U = np.column_stack([rng.normal(0, 0.05, n), rng.normal(0, 0.5, n)])
    kap = rng.normal(0, 0.02, n)
    af, _ = slip_angles(X[:, 1], X[:, 2], X[:, 3], X[:, 6], X[:, 4], kap, SAT)
    assert np.any(np.abs(af) > _peak_slip(SAT.Cf, SAT.Fyf_max, SAT.shape_f))
    Ae, Be, ce = discretize(X, U, kap, SAT, 0.05)
    Ab, Bb, cb = discretize_batch(X, U, kap, SAT, 0.05)
    np.testing.assert_allclose(Ab, Ae, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(Bb, Be, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cb, ce, rtol=1e-5, atol=1e-4)


def test_linearised_step_predicts_the_saturating_model_near_the_limit():
    # steady cornering at 45 m/s and 80 % of the axles' peak forces (an equilibrium of the
    # lateral rows): one ZOH step of the linearisation predicts a perturbed state's step
    # to second order in the perturbation
    from scipy.optimize import brentq

    from dartmpc.control.model.dynamics import rollout

    V, p = 45.0, SAT
    L = p.lf + p.lr
    kap = 0.8 * (p.Fyf_max + p.Fyr_max) / (p.m * V**2)
    Ff, Fr = p.m * V**2 * kap * p.lr / L, p.m * V**2 * kap * p.lf / L
    af = brentq(lambda a: axle_force(a, p.Cf, p.Fyf_max, p.shape_f)[0] - Ff, 0, 0.3)
    ar = brentq(lambda a: axle_force(a, p.Cr, p.Fyr_max, p.shape_r)[0] - Fr, 0, 0.3)
    e2 = ar - p.lr * kap
    da = af - e2 + p.lf * kap
    x0 = _state(0.0, 0.0, e2, 0.0, V, da)
    u0 = np.array([da, p.K_f * V / p.K_p])
    np.testing.assert_allclose(f(x0, u0, kap, p)[[1, 3, 4, 6]], 0.0, atol=1e-9)
    assert Fr > 0.8 * p.Fyr_max - 1.0 and ar > 0.3 * _peak_slip(p.Cr, p.Fyr_max, p.shape_r)
    A, B, c = discretize(x0, u0, kap, p, 0.05)
    errs = []
    for eps in (1e-2, 5e-3):
        dx = eps * np.array([0.5, 2.0, 0.2, 0.5, 5.0, 0.0, 0.2])
        exact = rollout(x0 + dx, u0[None], kap, p, 0.05, max_step=0.001)[-1]
        errs.append(np.linalg.norm((A @ (x0 + dx) + B @ u0 + c) - exact))
    assert errs[1] < 0.35 * errs[0]    # quadratic: halving the perturbation quarters the error
    assert errs[0] < 1e-3


def test_tyre_parameters_come_together_and_positive():
    with pytest.raises(ConfigError, match="all of"):
        replace(LIN, Fyf_max=9000.0)
    with pytest.raises(ConfigError, match="Fyr_max"):
        replace(SAT, Fyr_max=-1.0)
    d = {k: getattr(SAT, k) for k in SAT.__dataclass_fields__}
    assert ControllerParams.from_identification(d, saturating=True) == SAT
    assert ControllerParams.from_identification(d) == LIN          # the paper's model
    assert not ControllerParams.from_identification(
        {k: v for k, v in d.items() if k != "Fyr_max"}, saturating=True).saturating


@pytest.mark.parametrize("p", [LIN, SAT], ids=["linear", "saturating"])
def test_batched_discretisation_is_zero_exactly_outside_the_dynamics_pattern(p):
    """DYNAMICS_PATTERN (the MPCs' sparsity of [A_k | B_k]) covers every entry discretize_batch
    can make nonzero — low speeds and a floored 1 − κ e1 included — and no more."""
    from dartmpc.control.model.dynamics import DYNAMICS_PATTERN

    rng = np.random.default_rng(7)
    X = rng.normal(size=(200, 7)) * [1.0, 2.0, 0.2, 0.5, 1.0, 50.0, 0.2]
    X[:, I.VX] = rng.uniform(-2.0, 70.0, 200)
    X[:5, I.E1] = 30.0                           # 1 − κ e1 below its floor
    U = rng.normal(size=(200, 2)) * 0.3
    kap = rng.normal(size=200) * 0.04
    A, B, _ = discretize_batch(X, U, kap, p, 0.05)
    pat = np.asarray(DYNAMICS_PATTERN, dtype=bool)
    nonzero = np.concatenate([(A != 0).any(axis=0), (B != 0).any(axis=0)], axis=1)
    np.testing.assert_array_equal(nonzero, pat)
