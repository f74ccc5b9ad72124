"""Frenet planner: polynomials, obstacle avoidance and return, lane keeping, braking fallback."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError
from dartmpc.planning.frenet import (
    FrenetPlanner,
    FrenetPlannerParams,
    FrenetState,
    UniformLane,
    _eval_held,
    _quartic,
    _quintic,
)
from dartmpc.planning.prediction import signed_gap


@dataclass(frozen=True)
class Opp:  # same fields as dartmpc.control.base.OpponentObs
    s: float
    e: float
    vs: float = 0.0
    ve: float = 0.0
    length: float = 4.6
    width: float = 2.0


LANE = UniformLane(left=5.0, right=5.0)
PARAMS = FrenetPlannerParams()


def overlaps(plan, opps, params=PARAMS, L=None):
    """Raw footprint boxes (no margins) of the plan and constant-velocity opponents overlap."""
    for o in opps:
        s_o = o.s + o.vs * plan.t
        e_o = o.e + o.ve * plan.t
        ds = np.abs(signed_gap(plan.s, s_o, L))
        de = np.abs(plan.d - e_o)
        if np.any((ds < 0.5 * (params.ego_length + o.length))
                  & (de < 0.5 * (params.ego_width + o.width))):
            return True
    return False


def in_lane(plan, lane=LANE, params=PARAMS):
    half = 0.5 * params.ego_width
    return bool(np.all(plan.d[1:] + half <= lane.left + 1e-9)
                and np.all(plan.d[1:] - half >= -lane.right - 1e-9))


@settings(max_examples=40, deadline=None)
@given(
    d0=st.floats(-3, 3), v0=st.floats(-2, 2), a0=st.floats(-2, 2), dT=st.floats(-3, 3),
    T=st.floats(0.5, 5.0),
)
def test_quintic_meets_boundary_conditions(d0, v0, a0, dT, T):
    c = _quintic(d0, v0, a0, np.array([dT]), np.array([T]))
    t = np.array([0.0, T * (1 - 1e-12), T + 1.0])
    p, v, a, _ = _eval_held(c, np.array([T]), t)
    np.testing.assert_allclose([p[0, 0], v[0, 0], a[0, 0]], [d0, v0, a0], atol=1e-9)
    np.testing.assert_allclose([p[0, 1], v[0, 1], a[0, 1]], [dT, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose([p[0, 2], v[0, 2], a[0, 2]], [dT, 0.0, 0.0], atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(v0=st.floats(0, 40), a0=st.floats(-5, 5), vT=st.floats(0, 40), T=st.floats(0.5, 5.0))
def test_quartic_meets_boundary_conditions(v0, a0, vT, T):
    c = _quartic(3.0, v0, a0, np.array([vT]), np.array([T]))
    t = np.array([0.0, T * (1 - 1e-12), T + 2.0])
    p, v, a, _ = _eval_held(c, np.array([T]), t)
    np.testing.assert_allclose([p[0, 0], v[0, 0], a[0, 0]], [3.0, v0, a0], atol=1e-9)
    np.testing.assert_allclose([v[0, 1], a[0, 1]], [vT, 0.0], atol=1e-6)
    np.testing.assert_allclose(p[0, 2], p[0, 1] + 2.0 * vT, rtol=1e-9, atol=1e-6)


def test_free_lane_follows_reference_line_and_speed():
    plan = FrenetPlanner(LANE, 20.0).plan(FrenetState(s=0.0, s_d=15.0, d=1.0))
    assert not plan.no_free_candidate and plan.reason == "ok"
    assert abs(plan.d[-1]) < 1e-9 and plan.target_offset == 0.0
    assert plan.s_d[-1] == pytest.approx(20.0) and in_lane(plan)
    assert plan.n_candidates >= 200


def step_along(plan, t):
    """Perfect tracking: the Frenet state of the plan at time t (a grid point)."""
    k = round(t / (plan.t[1] - plan.t[0]))
    return FrenetState(plan.s[k], plan.s_d[k], plan.s_dd[k], plan.d[k], plan.d_d[k], plan.d_dd[k])


def test_avoids_static_obstacle_then_returns_to_reference():
    planner = FrenetPlanner(LANE, 20.0)
    obstacle = [Opp(s=60.0, e=0.0)]
    state = FrenetState(s=0.0, s_d=20.0)
    ds, passed_at = [], None
    for cycle in range(40):  # 8 s of closed loop, replanning every 0.2 s
        plan = planner.plan(state, obstacle)
        assert not plan.no_free_candidate
        assert not overlaps(plan, obstacle) and in_lane(plan)
        state = step_along(plan, 0.2)
        ds.append(state.d)
        if passed_at is None and state.s > 60.0 + 4.6 + 1.0:
            passed_at = cycle
    assert max(abs(d) for d in ds) > 2.0  # it went around
    assert passed_at is not None
    assert abs(ds[-1]) < 0.2  # and came back to the reference line


def test_blocked_lane_far_ahead_stays_behind():
    planner = FrenetPlanner(LANE, 20.0)
    wall = [Opp(s=80.0, e=e, width=3.4) for e in (-3.3, 0.0, 3.3)]
    plan = planner.plan(FrenetState(s=0.0, s_d=20.0), wall)
    assert not plan.no_free_candidate
    assert np.all(plan.s + 0.5 * PARAMS.ego_length < 80.0 - 2.3)
    assert plan.s_d[-1] < 20.0 and not overlaps(plan, wall)


def test_blocked_lane_close_ahead_brakes_and_flags():
    planner = FrenetPlanner(LANE, 20.0)
    wall = [Opp(s=25.0, e=e, width=3.4) for e in (-3.3, 0.0, 3.3)]
    plan = planner.plan(FrenetState(s=0.0, s_d=20.0, d=0.5), wall)
    assert plan.no_free_candidate and plan.reason == "collision" and plan.n_free == 0
    np.testing.assert_allclose(np.diff(plan.s_d)[:5], -PARAMS.brake_decel * PARAMS.dt)
    assert plan.s_d[-1] == 0.0 and np.all(np.diff(plan.s) >= -1e-12)
    assert plan.d[-1] == pytest.approx(0.5)  # holds its offset, inside the lane


def test_infeasible_curve_is_flagged_infeasible():
    planner = FrenetPlanner(UniformLane(5.0, 5.0, kappa=0.1), 40.0)
    plan = planner.plan(FrenetState(s=0.0, s_d=40.0))  # 160 m/s² lateral
    assert plan.no_free_candidate and plan.reason == "infeasible" and plan.n_feasible == 0


def test_same_inputs_same_output():
    planner = FrenetPlanner(LANE, 20.0)
    opps = [Opp(40.0, 0.5, 10.0, 0.0), Opp(70.0, -3.0, 15.0, 0.2)]
    a = planner.plan(FrenetState(0.0, 20.0, 0.0, 0.2, 0.1), opps)
    b = FrenetPlanner(LANE, 20.0).plan(FrenetState(0.0, 20.0, 0.0, 0.2, 0.1), opps)
    for f in ("s", "d", "s_d", "d_d"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.cost == b.cost


def test_moving_opponent_is_overtaken_without_overlap():
    planner = FrenetPlanner(LANE, 25.0)
    opp = [Opp(s=25.0, e=0.0, vs=12.0)]
    plan = planner.plan(FrenetState(s=0.0, s_d=25.0), opp)
    assert not plan.no_free_candidate and not overlaps(plan, opp)


def test_wraps_around_closed_track():
    L = 500.0
    planner = FrenetPlanner(LANE, 20.0, track_length=L)
    opp = [Opp(s=10.0, e=0.0)]  # just past the start line, 40 m ahead of the ego
    plan = planner.plan(FrenetState(s=470.0, s_d=20.0), opp)
    assert not plan.no_free_candidate and not overlaps(plan, opp, L=L)
    assert np.max(np.abs(plan.d)) > 2.0  # it had to swerve: the obstacle was seen across s = 0
    # the reference functions accept wrapped s
    k = 20
    assert plan.s[k] > L
    assert plan.e1_ref(plan.s[k] - L) == pytest.approx(plan.d[k])
    assert plan.v_ref(plan.s[k] - L) == pytest.approx(plan.s_d[k])


def test_offsets_respect_lane_and_narrow_lanes():
    narrow = UniformLane(left=1.2, right=1.2)
    plan = FrenetPlanner(narrow, 15.0).plan(FrenetState(s=0.0, s_d=15.0))
    assert not plan.no_free_candidate and in_lane(plan, narrow)


def test_rejects_bad_input():
    with pytest.raises(ConfigError):
        FrenetPlannerParams(dt=0.0)
    with pytest.raises(ConfigError):
        FrenetPlanner(LANE, 10.0).plan(FrenetState(s=float("nan"), s_d=1.0))
    with pytest.raises(ConfigError):
        replace(PARAMS, lat_durations=())


@st.composite
def traffic(draw):
    n = draw(st.integers(0, 3))
    return [Opp(s=draw(st.floats(15.0, 90.0)), e=draw(st.floats(-3.5, 3.5)),
                vs=draw(st.floats(0.0, 20.0)), ve=draw(st.floats(-0.3, 0.3)))
            for _ in range(n)]


@settings(max_examples=40, deadline=None)
@given(opps=traffic(), d0=st.floats(-2.0, 2.0), v0=st.floats(5.0, 25.0))
def test_chosen_plan_is_free_and_in_lane_or_flagged(opps, d0, v0):
    planner = FrenetPlanner(LANE, 20.0)
    plan = planner.plan(FrenetState(s=0.0, s_d=v0, d=d0), opps)
    if plan.no_free_candidate:
        assert plan.n_free == 0 and plan.s_d[-1] < v0
    else:
        assert not overlaps(plan, opps) and in_lane(plan)
        assert np.all(np.abs(plan.s_dd) <= PARAMS.a_lon_max + 1e-9)


def test_custom_predictor_is_used():
    class Frozen:  # opponents predicted to stay where they are
        name = "frozen"

        def predict(self, opponents, t_grid, *, track_length=None):
            from dartmpc.planning.prediction import predict_constant_velocity

            still = [Opp(o.s, o.e, 0.0, 0.0, o.length, o.width) for o in opponents]
            return predict_constant_velocity(still, t_grid, track_length=track_length)

    opp = [Opp(s=40.0, e=0.0, vs=20.0)]  # moving away at the ego's speed: no conflict
    assert FrenetPlanner(LANE, 20.0).plan(FrenetState(0.0, 20.0), opp).target_offset == 0.0
    frozen = FrenetPlanner(LANE, 20.0, predictor=Frozen()).plan(FrenetState(0.0, 20.0), opp)
    assert abs(frozen.target_offset) > 2.0  # now it is an obstacle to go around


def test_plan_resamples_on_another_time_grid():
    plan = FrenetPlanner(LANE, 20.0).plan(FrenetState(0.0, 20.0, d=1.0))
    s, d, v = plan.at([0.0, 0.05, 10.0])
    assert s[0] == 0.0 and d[0] == 1.0 and v[-1] == pytest.approx(plan.s_d[-1])
    assert plan.s[0] < s[1] < plan.s[1]


@settings(max_examples=40, deadline=None)
@given(data=st.data(), n_opp=st.integers(0, 4), closed=st.booleans(),
       kappa=st.sampled_from([0.0, 0.01, -0.03, 0.15]))
def test_compiled_candidates_choose_what_the_numpy_path_chooses(data, n_opp, closed, kappa):
    """The numba candidate loop (extra ``fast``) and the numpy arrays: same counts, same
    chosen candidate, cost to roundoff — with opponents ahead, beside, across the lap's end
    and none; curved lanes where curvature / lateral limits bind."""
    pytest.importorskip("numba")
    from dartmpc.planning import frenet

    fl = st.floats
    L = 400.0 if closed else None
    planner = FrenetPlanner(UniformLane(left=data.draw(fl(3.0, 8.0)), right=data.draw(fl(3.0, 8.0)),
                                        kappa=kappa), 30.0, track_length=L)
    s0 = data.draw(fl(0.0, 399.0)) if closed else 0.0
    state = FrenetState(s=s0, s_d=data.draw(fl(0.0, 40.0)), d=data.draw(fl(-2.0, 2.0)),
                        d_d=data.draw(fl(-2.0, 2.0)))
    opps = [Opp(s=(s0 + data.draw(fl(-20.0, 120.0))) % 400.0 if closed
                else data.draw(fl(-20.0, 120.0)),
                e=data.draw(fl(-4.0, 4.0)), vs=data.draw(fl(0.0, 30.0)),
                ve=data.draw(fl(-1.0, 1.0))) for _ in range(n_opp)]
    assert frenet._compiled_candidates() is not None
    got = planner.plan(state, opps)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(frenet, "_compiled_candidates", lambda: None)
        want = planner.plan(state, opps)
    assert (got.n_feasible, got.n_free, got.no_free_candidate, got.reason) == (
        want.n_feasible, want.n_free, want.no_free_candidate, want.reason)
    assert (got.target_offset, got.target_speed, got.lat_duration, got.lon_duration) == (
        want.target_offset, want.target_speed, want.lat_duration, want.lon_duration)
    if not want.no_free_candidate:
        assert got.cost == pytest.approx(want.cost, rel=1e-12)


@pytest.mark.parametrize("name", ["dart-gp", "dart-road"])
def test_compiled_road_lookups_are_the_tracks_to_the_bit(name):
    """The candidates' reference curvature and lane widths in compiled loops (extra ``fast``)
    are ``Track.curvature(wrap_s(s))`` and ``Track.widths(wrap_s(s))`` bit for bit — on a
    closed circuit (s wrapped, below 0, at and beyond the lap's end) and an open road (s
    beyond its ends), on large batches (the widths' bin table) and small ones (their
    searchsorted) — and a planner on the Track plans the same with them as without them."""
    pytest.importorskip("numba")
    from dartmpc.planning import frenet
    from dartmpc.planning.kernels import road_curvature, road_widths
    from dartmpc.planning.prediction import wrap_s
    from dartmpc.track import load_track

    tr = load_track(name)
    L = float(tr.length) if tr.closed else None
    rng = np.random.default_rng(0)
    s = np.concatenate([rng.uniform(-0.1 * tr.length, 1.1 * tr.length, 2000),
                        [0.0, tr.length, -1e-13, tr.length - 1e-12, tr.length + 1e-9,
                         2.5 * tr.length]])
    dseg, h = tr.curvature_tables()
    tables = [np.ascontiguousarray(a) for a in tr.width_tables()]
    for batch in (np.sort(s).reshape(-1, 2), s[-6:].reshape(2, 3), s[:8].reshape(1, 8)):
        kap, wl, wr = (np.empty(batch.shape) for _ in range(3))
        wrap = -1.0 if L is None else L
        road_curvature(batch, wrap, np.ascontiguousarray(dseg), float(h),
                       float(tr.length) if tr.closed else -1.0, kap)
        road_widths(batch, wrap, bool(tr.closed), float(tr.length), *tables, wl, wr)
        assert np.array_equal(kap, tr.curvature(wrap_s(batch, L)))
        want_l, want_r = tr.widths(wrap_s(batch, L))
        assert np.array_equal(wl, want_l) and np.array_equal(wr, want_r)

    planner = FrenetPlanner(tr, 25.0, track_length=L)
    assert planner._road_tables is not None
    opps = [Opp(s=60.0, e=0.5, vs=10.0), Opp(s=95.0, e=-1.0, vs=12.0)]
    for s0 in ((tr.length - 30.0, 5.0, 400.0) if tr.closed else (5.0, 100.0)):
        state = FrenetState(s=s0, s_d=28.0, d=0.4, d_d=0.1)
        near = [replace(o, s=(o.s + s0) % tr.length if tr.closed else o.s + s0) for o in opps]
        got = planner.plan(state, near)
        with pytest.MonkeyPatch.context() as m:
            m.setattr(frenet, "compiled_road", lambda: None)
            want = planner.plan(state, near)
        assert (got.cost, got.target_offset, got.target_speed, got.n_free) == (
            want.cost, want.target_offset, want.target_speed, want.n_free)
        assert np.array_equal(got.s, want.s) and np.array_equal(got.d, want.d)


def test_unique_is_numpys_to_the_bit():
    """The planner's ``_unique`` (issue 19, pa3: ``np.unique``'s sort path without its
    wrapping) returns ``np.unique``'s array bit for bit: duplicates, signed zeros, NaNs,
    one element, random values."""
    from dartmpc.planning.frenet import _unique

    rng = np.random.default_rng(5)
    cases = [np.array([0.0, -0.0, 3.0, 0.0]), np.array([-0.0, 0.0]), np.array([2.0]),
             np.array([1.0, np.nan, 1.0, np.nan, -2.0]), np.array([np.nan]),
             np.array([5.0, 5.0, 5.0])]
    cases += [np.round(rng.normal(0, 3, rng.integers(1, 12)), rng.integers(0, 3))
              for _ in range(200)]
    for a in cases:
        want = np.unique(a)
        got = _unique(a.copy())
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), a


@pytest.mark.parametrize("name", ["dart-gp", "dart-road"])
def test_lane_at_and_a_planned_sequence_are_the_fresh_ones(name):
    """Issue 19 (pa3): the start's lane widths by the compiled width kernel are the Track's
    (bit for bit), and a planner planning a sequence of states (the lane, ``d_ref`` and the
    durations changing between them) plans each exactly as a new planner does (nothing of
    one plan leaks into the next)."""
    pytest.importorskip("numba")
    from dartmpc.track import load_track

    tr = load_track(name)
    L = float(tr.length) if tr.closed else None
    planner = FrenetPlanner(tr, 25.0, track_length=L)
    rng = np.random.default_rng(2)
    for s in rng.uniform(0.0, tr.length, 50):
        wl, wr = planner._lane(np.array([s]))
        assert planner._lane_at(float(s)) == (float(wl[0]), float(wr[0]))
    opps = [Opp(s=60.0, e=0.5, vs=10.0)]
    s0s = [5.0, 5.0, 5.3, 200.0, 200.0, 200.0, 400.0]
    params = [PARAMS, PARAMS, PARAMS, PARAMS, replace(PARAMS, d_ref=0.7),
              replace(PARAMS, lat_durations=(2.0, 3.0)), PARAMS]
    for s0, p in zip(s0s, params):
        planner.params = p
        state = FrenetState(s=s0, s_d=20.0, d=0.3, d_d=0.05)
        near = [replace(o, s=o.s + s0) for o in opps]
        got = planner.plan(state, near)
        want = FrenetPlanner(tr, 25.0, p, track_length=L).plan(state, near)
        for f in ("s", "d", "s_d", "d_d", "s_dd", "d_dd"):
            assert getattr(got, f).tobytes() == getattr(want, f).tobytes(), (s0, f)
        assert (got.cost, got.target_offset, got.lat_duration) == (
            want.cost, want.target_offset, want.lat_duration)
        q = s0 + np.linspace(-5.0, 150.0, 31)   # FrenetPlan.refs: both references at once
        e1, v = got.refs(q)
        assert e1.tobytes() == got.e1_ref(q).tobytes() and v.tobytes() == got.v_ref(q).tobytes()


def test_candidate_grids_are_numpys_to_the_bit():
    """Issue 19 (pa3med): the planner's ``_linspace``, ``_clip``, ``_grid`` and the derivative
    factors of ``_eval_held`` give ``np.linspace``'s, ``np.clip``'s, ``np.repeat`` /
    ``np.tile``'s and the integer aranges' products bit for bit: random and tiny intervals
    (the step underflowing to 0), signed zeros, values on and outside the ends."""
    from dartmpc.planning.frenet import _clip, _derivative_factors, _grid, _linspace

    rng = np.random.default_rng(11)
    pairs = [(0.0, 1.0), (-0.0, 0.0), (-3.2, 5e-324), (1.0, 1.0 + 2e-16), (-1e-310, 1e-310)]
    pairs += [tuple(sorted(rng.normal(0, 4, 2))) for _ in range(300)]
    for lo, hi in pairs:
        for n in (1, 2, 3, 9, 10):
            want = np.linspace(lo, hi, n)
            assert _linspace(lo, hi, n).tobytes() == want.tobytes(), (lo, hi, n)
        for x in (lo, hi, 0.0, -0.0, 0.5 * (lo + hi), lo - 1.0, hi + 1.0, np.nan):
            want = np.clip(x, lo, hi)
            got = _clip(x, lo, hi)
            assert np.array([got]).tobytes() == np.array([want]).tobytes(), (x, lo, hi)
    for _ in range(50):
        a, b = rng.normal(size=rng.integers(1, 12)), rng.normal(size=rng.integers(1, 5))
        ra, tb = _grid(a, b)
        assert ra.tobytes() == np.repeat(a, b.size).tobytes()
        assert tb.tobytes() == np.tile(b, a.size).tobytes()
    for n_pow in (5, 6):
        c = rng.normal(size=(40, n_pow))
        (k,), (k2, k2m1), (k3, k3m1, k3m2) = _derivative_factors(n_pow)
        i1, i2, i3 = np.arange(1, n_pow), np.arange(2, n_pow), np.arange(3, n_pow)
        assert (c[:, 1:] * k).tobytes() == (c[:, 1:] * i1).tobytes()
        assert (c[:, 2:] * k2 * k2m1).tobytes() == (c[:, 2:] * i2 * (i2 - 1)).tobytes()
        assert ((c[:, 3:] * k3 * k3m1 * k3m2).tobytes()
                == (c[:, 3:] * i3 * (i3 - 1) * (i3 - 2)).tobytes())


def test_polynomial_coefficients_are_the_formulas_to_the_bit():
    """Issue 19 (pa3med): ``_quintic`` / ``_quartic`` with their duration terms cached give
    the closed-form coefficients computed in full bit for bit (float and integer durations,
    the same durations again from the cache)."""
    from dartmpc.planning.frenet import _quartic, _quintic

    rng = np.random.default_rng(12)
    for _ in range(100):
        n = int(rng.integers(1, 40))
        T = [np.array([1.5, 2.5, 3.5]), np.array([2.0, 4.0]), rng.uniform(0.3, 5.0, 3),
             np.array([2, 3])][int(rng.integers(0, 4))]
        T = np.tile(T, n)
        d0, v0, a0 = rng.normal(0, 3, 3)
        dT = rng.normal(0, 3, T.size)
        h = dT - d0
        want = np.zeros((T.size, 6))
        want[:, 0], want[:, 1], want[:, 2] = d0, v0, 0.5 * a0
        want[:, 3] = (20 * h - 12 * v0 * T - 3 * a0 * T**2) / (2 * T**3)
        want[:, 4] = (-30 * h + 16 * v0 * T + 3 * a0 * T**2) / (2 * T**4)
        want[:, 5] = (12 * h - 6 * v0 * T - a0 * T**2) / (2 * T**5)
        for _ in range(2):
            assert _quintic(d0, v0, a0, dT, T).tobytes() == want.tobytes()
        A, B = dT - v0 - a0 * T, -a0
        want = np.zeros((T.size, 5))
        want[:, 0], want[:, 1], want[:, 2] = d0, v0, 0.5 * a0
        want[:, 3] = (3 * A - B * T) / (3 * T**2)
        want[:, 4] = (B * T - 2 * A) / (4 * T**3)
        for _ in range(2):
            assert _quartic(d0, v0, a0, dT, T).tobytes() == want.tobytes()


@pytest.mark.parametrize("K", [3, 8, 41, 51, 127, 128])
def test_compiled_separable_costs_are_numpys_to_the_bit(K):
    """Issue 19 (pa3med): ``kernels.separable_costs`` gives the numpy path's ``c_lat``,
    ``c_lon`` and ``lon_ok`` bit for bit (numpy's pairwise summation order; horizons below
    8 and up to numpy's block of 128; magnitudes over many decades, zeros, a NaN, speeds below the
    floor and accelerations over the limit)."""
    pytest.importorskip("numba")
    from dartmpc.planning import frenet
    from dartmpc.planning.kernels import PAIRWISE_MAX, pairwise_sum, separable_costs

    assert frenet._PAIRWISE_MAX == PAIRWISE_MAX

    rng = np.random.default_rng(K)
    for trial in range(30):
        n_lat, n_lon = int(rng.integers(1, 40)), int(rng.integers(1, 25))
        scale = 10.0 ** rng.uniform(-6, 4, (1, K))
        d, dd, ddd, dj = (rng.normal(size=(n_lat, K)) * scale for _ in range(4))
        sd, sdd, sj, v_road = (rng.normal(size=(n_lon, K)) * scale for _ in range(4))
        sd = np.abs(sd) * 20.0 - (trial % 3 == 0) * 1e-5
        if trial == 1:
            dd[0, K // 2], sdd[0, 0] = np.nan, np.nan
        if trial == 2:
            d[:] = -0.0
        p = dict(k_j=float(rng.uniform(0, 1)), k_a=0.1, k_v=0.2, k_d=1.0, dt=0.1, k_lat=1.0,
                 k_lon=float(rng.uniform(0.5, 2)), a_lon_max=float(rng.uniform(0.1, 10)),
                 d_ref=float(rng.normal()))
        c_lat = p["k_j"] * (dj**2).sum(1) + p["k_a"] * (ddd**2).sum(1) + p["k_v"] * (dd**2).sum(1)
        c_lat = (c_lat + p["k_d"] * ((d - p["d_ref"]) ** 2).sum(1)) * p["dt"]
        c_lon = p["k_j"] * (sj**2).sum(1) + p["k_a"] * (sdd**2).sum(1)
        c_lon = (c_lon + p["k_v"] * ((sd - v_road) ** 2).sum(1)) * p["dt"]
        lon_ok = (np.abs(sdd) <= p["a_lon_max"]).all(1) & (sd >= -1e-6).all(1)
        c_lat, c_lon = p["k_lat"] * c_lat, p["k_lon"] * c_lon
        got = np.empty(n_lat), np.empty(n_lon), np.empty(n_lon, dtype=bool)
        w = np.array([p[k] for k in ("k_j", "k_a", "k_v", "k_d", "dt", "k_lat", "k_lon",
                                     "a_lon_max", "d_ref")])
        separable_costs(d, dd, ddd, dj, sd, sdd, sj, v_road, w, *got)
        assert got[0].tobytes() == c_lat.tobytes()
        assert got[1].tobytes() == c_lon.tobytes()
        assert np.array_equal(got[2], lon_ok)
        row = (dj[0] ** 2)
        assert np.array([0.0 + pairwise_sum(row, 0, K)]).tobytes() == np.array([row.sum()]).tobytes()


def test_plans_with_and_without_the_cost_kernel_are_the_same():
    """Issue 19 (pa3med): the planner with ``separable_costs`` plans what its numpy path
    plans, bit for bit, on a circuit with opponents (free, blocked, braking)."""
    pytest.importorskip("numba")
    from dartmpc.planning import frenet
    from dartmpc.track import load_track

    tr = load_track("dart-gp")
    planner = FrenetPlanner(tr, lambda s: 20.0 + 5.0 * np.sin(np.asarray(s) / 50.0), PARAMS,
                            track_length=float(tr.length))
    rng = np.random.default_rng(8)
    for _ in range(40):
        s0 = float(rng.uniform(0, tr.length))
        state = FrenetState(s=s0, s_d=float(rng.uniform(0, 40)), d=float(rng.normal(0, 1)),
                            d_d=float(rng.normal(0, 0.5)))
        near = [Opp(s=s0 + float(rng.uniform(5, 60)), e=float(rng.normal(0, 1)),
                    vs=float(rng.uniform(0, 30))) for _ in range(int(rng.integers(0, 4)))]
        got = planner.plan(state, near)
        with pytest.MonkeyPatch.context() as m:
            m.setattr(frenet, "_compiled_costs", lambda: None)
            want = planner.plan(state, near)
        assert (got.cost, got.target_offset, got.target_speed, got.n_feasible, got.n_free,
                got.reason) == (want.cost, want.target_offset, want.target_speed,
                                want.n_feasible, want.n_free, want.reason)
        for f in ("s", "d", "s_d", "d_d", "s_dd", "d_dd"):
            assert getattr(got, f).tobytes() == getattr(want, f).tobytes()
