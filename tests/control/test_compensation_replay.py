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


@settings(max_examples=40, deadline=None)
@given(data=st.data(), n_plans=st.integers(0, 3), feedback=st.booleans(),
       closed=st.booleans())
def test_compiled_replay_equals_the_runtime_law_in_python(data, n_plans, feedback, closed):
    """Ticks with no plan yet, plans in force with and without tube feedback (and bounds on the
    feedback's pedal), the error of the
    commands in flight and of the predicted state, commands clipped, a plan running out
    (underrun braking), s wrapped across the lap's end, fractional last steps."""
    fl = st.floats
    track = load_track("dart-short")
    kappa = TrackCurvature(track)
    L = track.length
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
        K = rng.normal(size=(2, MODEL.nx)) * 0.3 if feedback else None
        cap = (np.sort(rng.uniform(-1.0, 1.0, size=(n, 2)), axis=1)
               if data.draw(st.booleans()) else None)
        comp.history.push(Plan(t_start=t_start, dt=0.05, u=u, x=x, K=K, pedal_range=cap),
                          t_start + data.draw(fl(-0.05, 0.1)))
    x0 = np.array([0.2, 0.1, 0.02, 0.05, 30.0, s0 + 3.0 * rng.normal(), 0.01])
    d = data.draw(fl(0.0, 0.25, **finite))
    u_hold = np.array([data.draw(fl(-0.3, 0.3)), 0.0])
    args = (t, x0, d, kappa, u_hold, comp.t_a)
    np.testing.assert_allclose(comp.predict(*args), _python_predict(comp, *args), rtol=1e-12,
                               atol=1e-9)
