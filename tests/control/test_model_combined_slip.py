"""Combined slip in the controller model: the planned pedal's load transfer and friction-ellipse
share scale each axle's lateral curve, as in the plant."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import LIN_PARAMS, SAT_PARAMS, fd_jacobians
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.model.declaration import KINK_BAND, MODEL
from dartmpc.control.model.dynamics import (
    G,
    _f_scalar,
    combined_scales,
    discretize,
    discretize_batch,
    f,
    jacobians,
)
from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import RACE_CAR

LIN, SAT = LIN_PARAMS, SAT_PARAMS
COMB = replace(SAT, h_cg=0.3, drive_front_share=0.0, brake_front_share=0.7)
I = MODEL.index
finite = {"allow_nan": False, "allow_infinity": False}
states = st.tuples(st.floats(-2, 2, **finite), st.floats(-0.5, 0.5, **finite),
                   st.floats(-0.03, 0.03, **finite), st.floats(-0.1, 0.1, **finite),
                   st.floats(15, 70, **finite), st.floats(-0.04, 0.04, **finite))
# pedals outside the band around the kink at p = 0 (slopes faded there) and inside the ellipse
pedals = st.one_of(st.floats(-0.9, -KINK_BAND, **finite), st.floats(KINK_BAND, 0.6, **finite))


def _state(e1, de1, e2, de2, vx, da):
    return np.array([e1, de1, e2, de2, vx, 100.0, da])


def test_scales_are_the_plants_friction_ellipse_with_load_transfer():
    """λ = (F_z / F_z0) sqrt(1 − (F_x / (μ F_z))²) per axle, with the plant's load transfer
    m a h_cg / L and its drive / brake split, for the longitudinal force m K_p p."""
    p = COMB
    L = p.lf + p.lr
    for ped in (-0.9, -0.4, 0.2, 0.5):
        a = p.K_p * ped
        fz = np.array([p.lr, p.lf]) * p.m * G / L + np.array([-1.0, 1.0]) * p.m * a * p.h_cg / L
        share = (p.drive_front_share if ped > 0 else p.brake_front_share)
        fx = p.m * abs(a) * np.array([share, 1.0 - share])
        mu_fz = np.array([p.Fyf_max, p.Fyr_max]) * fz / (np.array([p.lr, p.lf]) * p.m * G / L)
        expected = mu_fz / np.array([p.Fyf_max, p.Fyr_max]) * np.sqrt(1 - (fx / mu_fz) ** 2)
        lam_f, lam_r, _, _ = combined_scales(ped, p)
        np.testing.assert_allclose([lam_f, lam_r], expected, rtol=1e-12)
    # full drive on the rear-driven car: the rear keeps little of its lateral curve
    assert float(combined_scales(1.0, p)[1]) < 0.35
    # without the spec values nothing is scaled
    one = combined_scales(np.array([-1.0, 0.5]), SAT)
    np.testing.assert_array_equal(np.stack(one), [[1, 1], [1, 1], [0, 0], [0, 0]])


@settings(max_examples=80, deadline=None)
@given(states, pedals, st.floats(-0.005, 0.005, **finite))
def test_combined_jacobians_match_central_differences(xs, ped, kappa):
    x, u = _state(*xs), np.array([0.01, ped])
    A, B = jacobians(x, u, kappa, COMB)
    fd_A, fd_B = fd_jacobians(x, u, kappa, COMB)
    np.testing.assert_allclose(A, fd_A, rtol=1e-5, atol=1e-5 * (1 + np.abs(fd_A).max()))
    np.testing.assert_allclose(B, fd_B, rtol=1e-5, atol=1e-5 * (1 + np.abs(fd_B).max()))
    np.testing.assert_allclose(_f_scalar(x, u[0], u[1], kappa, COMB), f(x, u, kappa, COMB),
                               rtol=1e-12, atol=1e-9)


def test_the_pedal_enters_the_lateral_rows_only_with_combined_slip():
    x, u = _state(0.2, 0.1, 0.02, 0.05, 40.0, 0.03), np.array([0.03, 0.5])
    _, B = jacobians(x, u, 0.01, COMB)
    assert B[I.DE1, MODEL.input.PEDAL] < 0          # drive unloads the front, saturates the rear
    _, B_sat = jacobians(x, u, 0.01, SAT)
    assert B_sat[I.DE1, MODEL.input.PEDAL] == 0 and B_sat[I.DE2, MODEL.input.PEDAL] == 0
    # at zero pedal the load ratios are 1 and nothing is shared: the pure-slip model
    u0 = np.array([0.03, 0.0])
    np.testing.assert_allclose(f(x, u0, 0.01, COMB), f(x, u0, 0.01, SAT), rtol=1e-15)


def test_pedal_slopes_fade_out_at_the_coasting_kink():
    """λ has different one-sided slopes at coasting; a tangent taken there must not
    extrapolate one side's slope across the kink (it would promise grip from braking)."""
    ped = np.array([-2 * KINK_BAND, -0.5 * KINK_BAND, 0.0, 0.5 * KINK_BAND, 2 * KINK_BAND])
    _, lam_r, dlam_f, dlam_r = combined_scales(ped, COMB)
    assert dlam_f[2] == 0.0 and dlam_r[2] == 0.0
    h = 1e-7
    for k in (0, 4):      # outside the band: the exact derivative
        fd = (np.stack(combined_scales(ped[k] + h, COMB)[:2])
              - np.stack(combined_scales(ped[k] - h, COMB)[:2])) / (2 * h)
        np.testing.assert_allclose([dlam_f[k], dlam_r[k]], fd, rtol=1e-6)
    for k in (1, 3):      # half way into the band: half of it
        fd = (np.stack(combined_scales(ped[k] + h, COMB)[:2])
              - np.stack(combined_scales(ped[k] - h, COMB)[:2])) / (2 * h)
        np.testing.assert_allclose([dlam_f[k], dlam_r[k]], 0.5 * fd, rtol=1e-6)
    # light drive loads the rear more than it uses of it; braking unloads and uses it
    assert lam_r[2] == 1.0 and lam_r[0] < 1.0 < lam_r[4]
    assert dlam_r[0] > 0 and dlam_f[4] < 0      # braking harder / driving harder: less grip


def test_fast_discretisation_equals_the_exact_zoh_with_combined_slip():
    rng = np.random.default_rng(4)
    n = 12
    X = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n),
                         rng.uniform(-0.03, 0.03, n), rng.uniform(-0.05, 0.05, n),
                         rng.uniform(20, 60, n), rng.uniform(0, 500, n),
                         rng.uniform(-0.03, 0.03, n)])
    U = np.column_stack([rng.uniform(-0.03, 0.03, n), rng.uniform(-1, 1, n)])
    kap = rng.uniform(-0.01, 0.01, n)
    Ad, Bd, cd, Ff, Fr = discretize_batch(X, U, kap, COMB, 0.05, forces=True)
    for k in range(n):
        A2, B2, c2 = discretize(X[k], U[k], kap[k], COMB, 0.05)
        np.testing.assert_allclose(Ad[k], A2, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(Bd[k], B2, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(cd[k], c2, rtol=1e-5, atol=1e-5)
    lam_f, lam_r, _, _ = combined_scales(U[:, 1], COMB)
    *_, Ff0, Fr0 = discretize_batch(X, U, kap, SAT, 0.05, forces=True)
    np.testing.assert_allclose(Ff, lam_f * Ff0, rtol=1e-12)
    np.testing.assert_allclose(Fr, lam_r * Fr0, rtol=1e-12)


def test_combined_slip_parameters_are_validated():
    with pytest.raises(ConfigError, match="combined slip"):
        replace(SAT, h_cg=0.3)                               # shares missing
    with pytest.raises(ConfigError, match="saturating"):
        replace(LIN, h_cg=0.3, drive_front_share=0.0, brake_front_share=0.7)
    with pytest.raises(ConfigError, match="brake_front_share"):
        replace(COMB, brake_front_share=1.2)
    with pytest.raises(ConfigError, match="h_cg"):
        replace(COMB, h_cg=-0.1)


def test_plan_a_takes_the_combined_slip_spec_from_the_vehicle():
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario

    over = {"controller": "plan-a", "compensation": "none", "compute_delay": "const:0",
            "track": "dart-short"}
    model = prepare(load_scenario("lap").with_overrides(over)).controller.solver.model
    assert model.combined
    assert (model.h_cg, model.drive_front_share, model.brake_front_share) == (
        RACE_CAR.h_cg, RACE_CAR.drive_front_share, RACE_CAR.brake_front_share)
    off = prepare(load_scenario("lap").with_overrides(
        {**over, "controller_config": {"combined_slip": False}})).controller.solver.model
    assert off.saturating and not off.combined
