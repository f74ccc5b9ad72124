"""The compiled replay of the low-level law in the delay shift (extra ``fast``) equals the
runtime's law replayed step by step in Python."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import SAT_PARAMS
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control import compensation
from dartmpc.control.base import Plan
from dartmpc.control.compensation import DelayCompensation
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import TrackCurvature
from dartmpc.track import load_track

pytest.importorskip("numba", reason="the compiled replay needs the 'fast' extra (numba)")

COMB = replace(SAT_PARAMS, h_cg=0.3, drive_front_share=0.0, brake_front_share=0.7)
finite = {"allow_nan": False, "allow_infinity": False}


def _python_predict(comp, *args):
    with pytest.MonkeyPatch.context() as m:
        m.setattr(compensation, "compiled_replay", lambda: None)
        return comp.predict(*args)


def _buffered(data, n_plans, feedback, closed):
    """(compensation with ``n_plans`` random plans buffered around t = 1 s, rng, t, s0, L)."""
    fl = st.floats
    L = load_track("dart-short").length
    comp = DelayCompensation("full", t_a=data.draw(fl(0.0, 0.05)), t_h=1.5, model=COMB,
                             s_period=L if closed else None,
                             pedal_gains=(data.draw(fl(0.5, 1.5)), data.draw(fl(0.5, 1.5))))
    rng = np.random.default_rng(data.draw(st.integers(0, 10**6)))
    t = 1.0
    s0 = L - 10.0 if closed else 300.0
    for j in range(n_plans):
        n = data.draw(st.integers(1, 12))
        t_start = t - 0.3 + 0.15 * j + data.draw(fl(0.0, 0.1))
        u = rng.normal(size=(n, 2)) * [0.2, 0.7]
        x = np.zeros((n + 1, MODEL.nx))
        x[:, MODEL.index.VX] = 30.0
        x[:, MODEL.index.S] = s0 + 30.0 * (t_start - t + 0.05 * np.arange(n + 1))
        x += rng.normal(size=x.shape) * 0.05
        K = (rng.normal(size=(2, MODEL.nx)) * 0.3
             if feedback and data.draw(st.integers(0, 3)) else None)
        cap = (np.sort(rng.uniform(-1.0, 1.0, size=(n, 2)), axis=1)
               if data.draw(st.booleans()) else None)
        comp.history.push(Plan(t_start=t_start, dt=0.05, u=u, x=x, K=K, pedal_range=cap),
                          t_start + data.draw(fl(-0.05, 0.1)))
    return comp, rng, t, s0, L


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n_plans=st.integers(0, 4), feedback=st.booleans(),
       flight=st.booleans())
def test_compiled_replay_inputs_are_the_python_lookups(data, n_plans, feedback, flight):
    """The per-tick inputs of the replay from the compiled look-ups equal the Python loop's
    (``PlanBuffer.lookup`` and ``nominal_state`` per tick) bit for bit: ticks before the first
    plan, plans of different start and arrival (late, stale), with and without feedback and
    pedal bounds, run out, in flight (with and without a known error), a tick on a step's
    edge (fraction 0), and no plan at all."""
    from dartmpc.control.model.dynamics import compiled_replay_inputs

    comp, _, t, _, _ = _buffered(data, n_plans, feedback, closed=False)
    n = data.draw(st.integers(1, 40))
    lag = data.draw(st.sampled_from([0.0, 0.03, 0.05, data.draw(st.floats(0.0, 0.2))]))
    e_now = np.full(MODEL.nx, 0.1) if flight else None
    want = comp._replay_inputs(t, lag, n, e_now)
    got = comp._compiled_replay_inputs(compiled_replay_inputs(), t, lag, n, e_now)
    for a, b in zip(got, want, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    # the whole prediction through either look-up: the same state bit for bit
    with pytest.MonkeyPatch.context() as m:
        m.setattr(compensation, "compiled_replay_inputs", lambda: None)
        python_lookups = comp.predict(t, np.full(MODEL.nx, 0.2), 0.1, TrackCurvature(
            load_track("dart-short")), np.array([0.1, 0.0]), lag)
    compiled = comp.predict(t, np.full(MODEL.nx, 0.2), 0.1, TrackCurvature(
        load_track("dart-short")), np.array([0.1, 0.0]), lag)
    np.testing.assert_array_equal(compiled, python_lookups)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), n_plans=st.integers(0, 3), feedback=st.booleans(),
       closed=st.booleans())
def test_compiled_replay_equals_the_runtime_law_in_python(data, n_plans, feedback, closed):
    """Ticks with no plan yet, plans in force with and without tube feedback (and bounds on the
    feedback's pedal), the error of the
    commands in flight and of the predicted state, commands clipped, a plan running out
    (underrun braking), s wrapped across the lap's end, fractional last steps."""
    fl = st.floats
    kappa = TrackCurvature(load_track("dart-short"))
    comp, rng, t, s0, _ = _buffered(data, n_plans, feedback, closed)
    x0 = np.array([0.2, 0.1, 0.02, 0.05, 30.0, s0 + 3.0 * rng.normal(), 0.01])
    d = data.draw(fl(0.0, 0.25, **finite))
    u_hold = np.array([data.draw(fl(-0.3, 0.3)), 0.0])
    args = (t, x0, d, kappa, u_hold, comp.t_a)
    np.testing.assert_allclose(comp.predict(*args), _python_predict(comp, *args), rtol=1e-12,
                               atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n_plans=st.integers(0, 4), feedback=st.booleans(),
       closed=st.booleans())
def test_compiled_shift_is_the_two_predictions(data, n_plans, feedback, closed):
    """``full`` mode's shift in one compiled call (``kernels.shift_predictions``) gives the
    states of its two :meth:`DelayCompensation.predict` calls bit for bit: plans with and
    without feedback and pedal bounds, late and stale ones, a commands' error in flight or
    none, s across the lap's end, no computation delay or no actuation delay (a prediction
    over 0 s keeps its start)."""
    fl = st.floats
    kappa = TrackCurvature(load_track("dart-short"))
    comp, rng, t, s0, _ = _buffered(data, n_plans, feedback, closed)
    x0 = np.array([0.2, 0.1, 0.02, 0.05, 30.0, s0 + 3.0 * rng.normal(), 0.01])
    bound = data.draw(st.sampled_from([0.0, 0.06, data.draw(fl(0.0, 0.2, **finite))]))
    u_hold = np.array([data.draw(fl(-0.3, 0.3)), 0.0])
    fused = comp._compiled_shift(t, x0, bound, kappa, u_hold)
    assert fused is not None
    x_start = comp.predict(t, x0, bound, kappa, u_hold, comp.t_a)
    x_init = comp.predict(t + bound, x_start, comp.t_a, kappa, u_hold, comp.t_a)
    np.testing.assert_array_equal(fused[0], x_start)
    np.testing.assert_array_equal(fused[1], x_init)
    shift = comp.shift(t, x0, bound, kappa, u_hold)   # prunes the buffer: last
    np.testing.assert_array_equal(shift.x_init, x_init)
    np.testing.assert_array_equal(shift.x_start, x_start)
