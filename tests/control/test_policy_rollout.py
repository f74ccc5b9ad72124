"""The guard's batched policy rollout is the step-by-step closed loop, exactly."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from dartmpc.control.compensation import model_params_for
from dartmpc.control.learned.guard import policy_rollout, policy_rollout_stepwise
from dartmpc.control.learned.policy import load_policy
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.track import load_track

I = MODEL.index


@lru_cache(maxsize=1)
def _setup():
    from dartmpc.vehicle import RACE_CAR, identify_all

    track = load_track("dart-short")
    p = model_params_for("full", ControllerParams.from_identification(identify_all(RACE_CAR)))
    return track, p


def _speed(s):
    return 30.0 + 5.0 * np.sin(np.asarray(s) / 50.0)


def _pursuit(xi):
    """A smooth nonlinear policy of the features (steer to the waypoint, track v_target)."""
    xi = np.asarray(xi, dtype=float)
    delta = 0.4 * np.tanh(2.0 * np.arctan2(xi[:, 1], xi[:, 0]) + 0.3 * xi[:, 2])
    pedal = np.tanh(0.3 * (xi[:, 4] - xi[:, 3]))
    return np.column_stack([delta, pedal])


def _x0(s, v, e1=0.4, e2=0.05):
    x = np.zeros(7)
    x[I.E1], x[I.E2], x[I.VX], x[I.S] = e1, e2, v, s
    return x


@pytest.mark.parametrize("s0", [10.0, 300.0, 1e3])
def test_batched_rollout_is_the_stepwise_one_with_and_without_a_guess(s0):
    track, p = _setup()
    x0 = _x0(track.length - 20.0 + s0, 32.0)         # across the lap's end too
    want = policy_rollout_stepwise(_pursuit, x0, 20, 0.05, p, track, _speed)
    got = policy_rollout(_pursuit, x0, 20, 0.05, p, track, _speed)
    assert want is not None and got is not None
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[0], want[0])
    guess = np.vstack([want[1][2:], want[1][-2:]])   # last cycle's commands, shifted
    x1 = want[0][2] + np.array([0.05, 0.0, 0.01, 0.0, 0.3, 0.0, 0.0])
    np.testing.assert_array_equal(
        policy_rollout(_pursuit, x1, 20, 0.05, p, track, _speed, guess=guess)[1],
        policy_rollout_stepwise(_pursuit, x1, 20, 0.05, p, track, _speed)[1])


def test_shipped_policy_batched_rollout_equals_the_stepwise_one():
    track, p = _setup()
    pol = load_policy(None)
    for s0, v in ((50.0, 35.0), (700.0, 25.0)):
        x0 = _x0(s0, v, e1=-0.3)
        want = policy_rollout_stepwise(pol, x0, 20, 0.05, p, track, _speed)
        got = policy_rollout(pol, x0, 20, 0.05, p, track, _speed)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-6)   # float32 batches


def test_a_policy_failing_later_in_the_horizon_fails_the_rollout_as_stepwise():
    track, p = _setup()

    def fails_fast(xi):
        out = _pursuit(xi)
        out[np.asarray(xi)[:, 3] > 33.0] = np.nan      # fails once the car is fast
        return out

    def accelerate(xi):
        out = fails_fast(xi)
        out[:, 1] = np.where(np.isnan(out[:, 1]), np.nan, 1.0)
        return out

    x0 = _x0(100.0, 31.0, e1=0.0, e2=0.0)
    assert policy_rollout_stepwise(accelerate, x0, 20, 0.05, p, track, _speed) is None
    assert policy_rollout(accelerate, x0, 20, 0.05, p, track, _speed) is None
    slow = _x0(100.0, 20.0, e1=0.0, e2=0.0)    # never fast: both succeed, equal
    np.testing.assert_array_equal(
        policy_rollout(fails_fast, slow, 20, 0.05, p, track, _speed)[1],
        policy_rollout_stepwise(fails_fast, slow, 20, 0.05, p, track, _speed)[1])


def _profile(track):
    from dartmpc.planning.velocity import InterpProfile

    s = np.linspace(0.0, track.length, 200, endpoint=False)
    s_k, v_k = np.r_[s, track.length], np.r_[_speed(s), _speed(0.0)]
    return InterpProfile(s_k, v_k, track.length, track.closed)


def test_shipped_policy_reads_as_an_mlp_equal_to_onnx_runtime():
    pol = load_policy(None)
    assert pol.mlp is not None and list(pol.mlp.dims[[0, -1]]) == [5, 2]
    rng = np.random.default_rng(3)
    xi = (rng.normal(size=(64, 5)) * [5, 2, 0.3, 20, 20] + [10, 0, 0, 40, 40]).astype(np.float32)
    np.testing.assert_allclose(pol.mlp(xi), pol(xi), rtol=0, atol=1e-6)


@pytest.mark.parametrize("compiled", [True, False])
def test_shipped_policy_rollout_with_a_knot_profile_is_the_stepwise_one(compiled, monkeypatch):
    """The compiled rollout (features, float32 MLP, RK4 in one kernel) and its fallback
    without numba (the batched sweeps) both equal the step-by-step ONNX Runtime rollout to
    float32 roundoff, across the lap's end too."""
    from dartmpc.control.learned import guard
    from dartmpc.control.model.dynamics import compiled_policy_rollout

    if compiled and compiled_policy_rollout() is None:
        pytest.skip("the fast extra (numba) is not installed")
    if not compiled:
        monkeypatch.setattr(guard, "compiled_policy_rollout", lambda: None)
    track, p = _setup()
    pol, prof = load_policy(None), _profile(track)
    assert (guard.compiled_rollout_args(pol, track, prof) is not None) == compiled
    for s0, v, e1 in ((50.0, 35.0, -0.3), (track.length - 15.0, 28.0, 0.5), (700.0, 25.0, 0.0)):
        x0 = _x0(s0, v, e1=e1)
        want = policy_rollout_stepwise(pol, x0, 20, 0.05, p, track, prof)
        got = policy_rollout(pol, x0, 20, 0.05, p, track, prof)
        assert want is not None and got is not None
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-5)
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-4)


def test_compiled_rollout_fails_as_the_stepwise_one_on_a_diverging_state():
    track, p = _setup()
    pol, prof = load_policy(None), _profile(track)
    x0 = _x0(100.0, 30.0)
    x0[I.VX] = np.nan
    assert policy_rollout_stepwise(pol, x0, 20, 0.05, p, track, prof) is None
    assert policy_rollout(pol, x0, 20, 0.05, p, track, prof) is None
