"""The numba instances of the declared model (extra ``fast``) equal its numpy instances: the
generated linearisation in the augmented-matrix kernel, the right-hand side in the rollout."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import LIN_PARAMS, SAT_PARAMS
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.model import dynamics as model
from dartmpc.control.model.declaration import KINK_BAND, MODEL
from dartmpc.control.model.dynamics import discretize_batch

pytest.importorskip("numba", reason="the compiled kernel needs the 'fast' extra (numba)")

COMB = replace(SAT_PARAMS, h_cg=0.3, drive_front_share=0.0, brake_front_share=0.7)
I = MODEL.index
finite = {"allow_nan": False, "allow_infinity": False}


def _numpy_path(*args, **kw):
    with pytest.MonkeyPatch.context() as m:
        m.setattr(model, "_compiled_kernel", lambda: None)
        return discretize_batch(*args, **kw)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), n=st.integers(1, 30), which=st.sampled_from(["lin", "sat", "comb"]))
def test_compiled_kernel_equals_the_numpy_path(data, n, which):
    """Same matrices and axle forces to roundoff, over the branches: speed below the 1 m/s
    floor, ``1 − κ e1`` below its floor, slip beyond the tyre peak (floored tangent), pedals
    inside the kink band, braking, driving and load-transfer floors."""
    p = {"lin": LIN_PARAMS, "sat": SAT_PARAMS, "comb": COMB}[which]
    fl = st.floats
    X = np.array([[data.draw(fl(-3, 3, **finite)), data.draw(fl(-4, 4, **finite)),
                   data.draw(fl(-0.6, 0.6, **finite)), data.draw(fl(-2, 2, **finite)),
                   data.draw(st.one_of(fl(0, 1.5, **finite), fl(1.5, 90, **finite))),
                   data.draw(fl(0, 5000, **finite)), data.draw(fl(-0.4, 0.4, **finite))]
                  for _ in range(n)])
    U = np.array([[data.draw(fl(-0.4, 0.4, **finite)),
                   data.draw(st.one_of(fl(-3, 3, **finite),
                                       fl(-KINK_BAND, KINK_BAND, **finite)))]
                  for _ in range(n)])
    kap = np.array([data.draw(st.one_of(fl(-0.05, 0.05, **finite), st.sampled_from([0.5, -0.5])))
                    for _ in range(n)])
    assert model._compiled_kernel() is not None
    got = discretize_batch(X, U, kap, p, 0.05, forces=True)
    want = _numpy_path(X, U, kap, p, 0.05, forces=True)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()))


def test_compiled_kernel_leaves_the_structural_zeros_exact():
    """The MPC's constraint pattern drops the entries DYNAMICS_PATTERN marks 0: the kernel must
    produce exact zeros there, as the numpy path does."""
    rng = np.random.default_rng(5)
    X = rng.normal(size=(30, MODEL.nx)) * [1, 1, 0.2, 0.5, 20, 100, 0.1] + [0, 0, 0, 0, 40, 0, 0]
    U = rng.normal(size=(30, MODEL.nu)) * [0.1, 0.5]
    A, B, _ = discretize_batch(X, U, rng.normal(size=30) * 0.03, COMB, 0.05)
    keep = np.asarray(model.DYNAMICS_PATTERN, dtype=bool)
    AB = np.concatenate([A, B], axis=2)
    assert np.all(AB[:, ~keep] == 0.0)
    assert np.all(AB[:, keep].any(axis=0))   # and the pattern is not looser than needed


def _numpy_rollout(*args, **kw):
    with pytest.MonkeyPatch.context() as m:
        m.setattr(model, "_compiled_rollout", lambda: None)
        return model.rollout(*args, **kw)


@settings(max_examples=30, deadline=None)
@given(data=st.data(), n=st.integers(1, 8), which=st.sampled_from(["lin", "sat", "comb"]),
       kind=st.sampled_from(["track", "scalar", "array"]), dt=st.sampled_from([0.05, 0.01, 0.007]))
def test_compiled_rollout_equals_the_python_rollout(data, n, which, kind, dt):
    """Same RK4 states to roundoff: the model's branches (speed floor, saturated and combined
    tyres, ``1 − κ e1`` floor), curvature from the reference's spline across the lap's start
    and end (unwrapped s), per step or constant, whole and fractional last steps."""
    from dartmpc.track import load_track

    p = {"lin": LIN_PARAMS, "sat": SAT_PARAMS, "comb": COMB}[which]
    fl = st.floats
    track = load_track("dart-short")
    x0 = np.array([data.draw(fl(-3, 3, **finite)), data.draw(fl(-4, 4, **finite)),
                   data.draw(fl(-0.5, 0.5, **finite)), data.draw(fl(-1, 1, **finite)),
                   data.draw(st.one_of(fl(0, 1.5, **finite), fl(1.5, 80, **finite))),
                   data.draw(fl(-50, track.length + 50, **finite)),
                   data.draw(fl(-0.3, 0.3, **finite))])
    U = np.array([[data.draw(fl(-0.4, 0.4, **finite)), data.draw(fl(-1.5, 1.5, **finite))]
                  for _ in range(n)])
    kappa = {"track": model.TrackCurvature(track), "scalar": data.draw(fl(-0.05, 0.05)),
             "array": np.array([data.draw(fl(-0.5, 0.5)) for _ in range(max(1, n - 1))])}[kind]
    duration = data.draw(st.one_of(st.none(), fl(0.0, n * dt, **finite)))
    assert model._compiled_rollout() is not None
    got = model.rollout(x0, U, kappa, p, dt, duration=duration)
    want = _numpy_rollout(x0, U, kappa, p, dt, duration=duration)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(want).max()))


def test_track_curvature_is_the_tracks():
    """The compiled spline evaluation is ``Track.curvature(Track.wrap(s))`` on a closed and an
    open reference, beyond both ends."""
    from dartmpc.control.model.kernels import spline_curvature
    from dartmpc.track import load_track

    for name in ("dart-short", "dart-road"):
        track = load_track(name)
        kc = model.TrackCurvature(track)
        for s in np.linspace(-30.0, track.length + 30.0, 301):
            want = float(track.curvature(track.wrap(s)))
            assert kc(s) == want
            assert spline_curvature(s, *kc.tables) == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_building_a_controller_compiles_its_cycle_kernels():
    """With ``--compute-delay measured`` the first cycle's wall-clock time is its delay: the
    kernels it calls must be compiled (or loaded) when the controller is built."""
    from fakes import StraightReference

    from dartmpc.control.controllers.plan_a import PlanAController
    from dartmpc.control.model import kernels
    from dartmpc.planning import kernels as planning_kernels
    from dartmpc.planning.frenet import FrenetPlanner, UniformLane
    from dartmpc.track import load_track

    track = load_track("dart-short")
    PlanAController(track, lambda s: np.full(np.shape(s), 20.0), COMB, compensation="full",
                    t_a=0.03)
    PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), LIN_PARAMS)
    assert kernels.rollout_steps.signatures and kernels.augmented_entries.signatures
    assert kernels.zoh_exponential.signatures and kernels.traction_bounds.signatures
    assert kernels.qp_vectors.signatures and kernels.shift_predictions.signatures
    assert (planning_kernels.road_curvature.signatures
            and planning_kernels.road_widths.signatures)   # Plan A's curvature / lane widths
    FrenetPlanner(UniformLane(4.0, 4.0), 20.0)
    assert planning_kernels.best_candidate.signatures


# the friction ellipse's edge cases: a force saturating the axle alone, zero, -0, NaN, ±inf
_FORCES = np.concatenate([np.random.default_rng(3).normal(0.0, 6000.0, 400),
                          [np.nan, np.inf, -np.inf, 0.0, -0.0, 8000.0, -8000.0, 9000.0]])


@pytest.mark.parametrize("peak, mass_part, slope", [
    (8000.0, 800.0, 0.05), (8000.0, 800.0, -0.05), (8000.0, 0.0, 0.0), (8000.0, 400.0, -0.05),
    (8000.0, 800.0, 1.0), (9300.0, 1200.0, -0.03), (5000.0, 100.0, 0.1), (8000.0, 400.0, 0.05)])
def test_compiled_axle_room_is_the_numpy_one(peak, mass_part, slope):
    """The scalar axle room (the compiled kernel's source) and its numba instance give
    :func:`axle_room`'s numbers bit for bit on every branch of the quadratic (A > 0, A < 0,
    A = 0 with (8000, 400, ±0.05)), NaN and infinite forces included."""
    from dartmpc.control.model import kernels
    from dartmpc.vehicle.traction import axle_quadratic, axle_room, axle_room_scalar

    want = axle_room(_FORCES, peak, mass_part, slope)
    A, B, peak2 = axle_quadratic(peak, mass_part, slope)
    for room in (axle_room_scalar, kernels._axle_room):
        got = np.array([room(float(f), A, B, peak2, slope) for f in _FORCES])
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("rear, brake_front", [(1.0, 0.6), (0.0, 0.65), (0.5, None)])
def test_compiled_traction_limits_are_the_numpy_ones(rear, brake_front):
    """Plan A's traction limits through the compiled kernel equal the numpy path's bit for bit
    (rear, front and all-wheel drive; without the combined-slip spec values only the drive
    bound at the static loads, the brake one -inf), NaN forces propagated to both bounds."""
    from dartmpc.control.controllers.plan_a import PlanAConfig
    from dartmpc.control.qp.plan_a_problem import PlanAProblem
    from dartmpc.control.qp.tube_mpc import MPCConfig
    from fakes import StraightReference

    spec = ({} if brake_front is None else
            {"h_cg": 0.55, "drive_front_share": 1.0 - rear, "brake_front_share": brake_front})
    sat = replace(SAT_PARAMS, Fyf_max=9300.0, Fyr_max=8600.0, **spec)
    prob = PlanAProblem(StraightReference(), lambda s: np.full(np.shape(s), 20.0),
                        replace(PlanAConfig(), mpc=MPCConfig()), sat, sat, drive_rear_share=rear)
    Ff, Fr = _FORCES[:200].copy(), _FORCES[200:400].copy()
    Ff[:8], Fr[-8:] = _FORCES[400:], _FORCES[400:]
    got = prob.traction_limits(Ff, Fr)
    with pytest.MonkeyPatch.context() as m:
        m.setattr("dartmpc.control.qp.plan_a_problem.compiled_traction_bounds", lambda: None)
        want = prob.traction_limits(Ff, Fr)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.isnan(got[1]).any() and (brake_front is None or np.isnan(got[0]).any())
    assert brake_front is not None or np.all(got[0] == -np.inf)


@pytest.mark.parametrize("which", ["lin", "sat", "comb"])
@pytest.mark.parametrize("v0", [0.3, 1.5, 3.0, 5.0])
def test_rollout_from_near_standstill_stays_bounded_and_matches_a_fine_step_reference(which, v0):
    """Braking from (or to) a near standstill: the lateral rates ~ (C_f + C_r)/(m V) exceed
    what an RK4 step of max_step = 0.01 s can follow below ~4 m/s (the step count of
    ``rk4_substeps``; with one sub-step per 0.01 s e1 reached ~1e30 m within 0.5 s from 0.3-3
    m/s). Both the compiled and the Python rollout stay bounded and match RK4 at 0.2 ms."""
    p = {"lin": LIN_PARAMS, "sat": SAT_PARAMS, "comb": COMB}[which]
    x0 = np.array([0.3, 0.2, 0.02, 0.1, v0, 10.0, 0.05])
    U = np.tile([0.05, -1.0], (10, 1))
    ref = model.rollout(x0, np.tile([0.05, -1.0], (500, 1)), 0.002, p, 0.001,
                        max_step=0.0002)[::50]
    for X in (model.rollout(x0, U, 0.002, p, 0.05), _numpy_rollout(x0, U, 0.002, p, 0.05)):
        assert np.all(np.isfinite(X)) and np.abs(X[:, [I.E1, I.DE1, I.E2, I.DE2]]).max() < 2.0
        np.testing.assert_allclose(X, ref, rtol=0, atol=1e-4)


def test_delay_replay_from_near_standstill_stays_bounded_and_matches_a_fine_step_reference():
    """The delay shift's compiled replay (one RK4 step a 0.01 s tick unless stiff) of a brake
    held from 2 m/s through the stop: bounded, and as a fine-step rollout of the same brake."""
    from dartmpc.control.model import kernels as kn
    from dartmpc.track import load_track

    p = SAT_PARAMS
    kappa = model.TrackCurvature(load_track("dart-short"))
    x0 = np.array([0.3, 0.2, 0.02, 0.1, 2.0, 10.0, 0.05])
    n, h, brake = 40, 0.01, -0.6
    X = np.empty((n + 1, MODEL.nx))
    pv, sat, comb = model.compiled_model_args(p)
    kn.replay_steps(x0, 0.0, h, n * h, 0.0, np.full(n, kn.UNDERRUN, dtype=np.int64),
                    np.zeros((n, 2)), np.zeros((n, 2, MODEL.nx)), np.zeros((n, MODEL.nx)),
                    np.full((n, 2), np.inf) * [-1, 1], np.zeros(MODEL.nx), 0.05, p.delta_max,
                    brake, np.ones(2), -1.0, 1e-9, *kappa.tables, pv, sat, comb, X)
    ref = model.rollout(x0, np.tile([0.05, brake], (n * 50, 1)), kappa, p, h / 50,
                        max_step=h / 50)[::50]
    assert np.all(np.isfinite(X)) and np.abs(X[:, [I.E1, I.DE1, I.E2, I.DE2]]).max() < 2.0
    np.testing.assert_allclose(X, ref, rtol=0, atol=1e-4)


@pytest.mark.parametrize("closed", [True, False])
def test_plan_a_road_kernels_are_the_tracks_methods(closed):
    """Plan A's curvature along the horizon and its lane widths through the planner's compiled
    road kernels equal ``Track.curvature`` / ``Track.widths`` (the numpy path, a reference
    without the tables) bit for bit: arc lengths across the lap's end, before the start and
    beyond the end of an open track."""
    from dataclasses import replace as dc_replace

    from dartmpc.control.controllers.plan_a import PlanAConfig
    from dartmpc.control.qp.plan_a_problem import ZERO_TIGHTENING, PlanAProblem
    from dartmpc.control.qp.tube_mpc import MPCConfig
    from dartmpc.track import load_track

    track = load_track("dart-short" if closed else "dart-road")
    assert track.closed == closed
    cfg = dc_replace(PlanAConfig(), mpc=MPCConfig())
    prob = PlanAProblem(track, lambda s: np.full(np.shape(s), 20.0), cfg, COMB, COMB)
    assert prob._road is not None
    rng = np.random.default_rng(1)
    N = cfg.mpc.N
    for s0 in (track.length - 20.0, 5.0, 0.5 * track.length, -3.0, track.length + 2.0):
        X = np.zeros((N + 1, MODEL.nx))
        X[:, MODEL.index.VX] = 30.0
        X[:, MODEL.index.S] = s0 + 1.5 * np.arange(N + 1) + rng.normal(0, 0.1, N + 1)
        U = np.zeros((N, MODEL.nu))
        got = prob.linearise(X, U)
        d_got = prob.assemble(X[0], got, np.zeros(2), ZERO_TIGHTENING, 0.0, np.zeros_like(X))
        road, prob._road = prob._road, None
        try:
            want = prob.linearise(X, U)
            d_want = prob.assemble(X[0], want, np.zeros(2), ZERO_TIGHTENING, 0.0,
                                   np.zeros_like(X))
        finally:
            prob._road = road
        np.testing.assert_array_equal(got.kappa, want.kappa)
        np.testing.assert_array_equal(got.kappa, np.asarray(track.curvature(got.s)))
        for name in ("e1_left", "e1_right", "cbf_left", "cbf_right"):
            np.testing.assert_array_equal(getattr(d_got, name), getattr(d_want, name))

