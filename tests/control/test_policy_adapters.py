"""Policy adapters: ONNX / callable / torch, shape checks, run-time failures → counted fallback."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from dartmpc.control.base import Observation
from dartmpc.control.controllers.plan_b import LEOnlyController
from dartmpc.control.learned.policy import (
    SHIPPED_POLICY,
    CallablePolicy,
    OnnxPolicy,
    checked_call,
    features,
    load_policy,
)
from dartmpc.errors import PolicyError
from dartmpc.track import Track


def _linear_onnx(path, n_in=5, n_out=2, scale=0.1):
    """A tiny ONNX model y = x W (W: n_in × n_out, W[i, j] = scale (i + 1) (j + 1))."""
    W = scale * np.outer(np.arange(1, n_in + 1), np.arange(1, n_out + 1)).astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["xi", "W"], ["u"])], "lin",
        [helper.make_tensor_value_info("xi", TensorProto.FLOAT, ["n", n_in])],
        [helper.make_tensor_value_info("u", TensorProto.FLOAT, ["n", n_out])],
        [helper.make_tensor("W", TensorProto.FLOAT, W.shape, W.ravel())])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return W


def _nan_onnx(path):
    """y = x · 0 / 0 → NaN for every input."""
    z = np.zeros((5, 2), np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["xi", "Z"], ["m"]), helper.make_node("Div", ["m", "m"], ["u"])],
        "nan", [helper.make_tensor_value_info("xi", TensorProto.FLOAT, ["n", 5])],
        [helper.make_tensor_value_info("u", TensorProto.FLOAT, ["n", 2])],
        [helper.make_tensor("Z", TensorProto.FLOAT, z.shape, z.ravel())])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))


def test_onnx_policy_matches_its_weights(tmp_path):
    W = _linear_onnx(tmp_path / "lin.onnx")
    pol = load_policy(tmp_path / "lin.onnx")
    xi = np.random.default_rng(0).normal(size=(7, 5))
    np.testing.assert_allclose(pol(xi), xi @ W, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("n_in,n_out", [(4, 2), (6, 2), (5, 3), (5, 1)])
def test_onnx_wrong_shapes_rejected_at_load(tmp_path, n_in, n_out):
    _linear_onnx(tmp_path / "bad.onnx", n_in, n_out)
    with pytest.raises(PolicyError, match="shape"):
        OnnxPolicy(tmp_path / "bad.onnx")


def test_corrupt_and_missing_files_raise_policy_error(tmp_path):
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"\x08\x01garbage that is not a protobuf" * 10)
    with pytest.raises(PolicyError, match="not a loadable ONNX model"):
        load_policy(bad)
    with pytest.raises(PolicyError, match="no such file"):
        load_policy(tmp_path / "missing.onnx")


def test_callable_wrong_size_and_nan_are_detected():
    wrong = CallablePolicy(lambda xi: np.zeros((len(xi), 3)))
    with pytest.raises(PolicyError, match="shape"):
        wrong(np.zeros((1, 5)))
    assert checked_call(wrong, np.zeros((1, 5))) is None
    nan = CallablePolicy(lambda xi: np.full((len(xi), 2), np.nan))
    assert checked_call(nan, np.zeros((2, 5))) is None
    boom = CallablePolicy(lambda xi: 1 / 0)
    assert checked_call(boom, np.zeros((1, 5))) is None
    ok = CallablePolicy(lambda row: np.array([0.1, 0.2]))     # per-row callable
    np.testing.assert_allclose(checked_call(ok, np.zeros((1, 5))), [[0.1, 0.2]])
    with pytest.raises(PolicyError, match="not callable"):
        CallablePolicy(3.0)


def test_torch_module_adapter():
    torch = pytest.importorskip("torch")
    lin = torch.nn.Linear(5, 2)
    pol = load_policy(lin)
    xi = np.ones((3, 5), np.float32)
    with torch.no_grad():
        ref = lin(torch.as_tensor(xi)).numpy()
    np.testing.assert_allclose(pol(xi), ref, rtol=1e-6)
    with pytest.raises(PolicyError, match="shape"):
        load_policy(torch.nn.Linear(5, 4))(xi)


def _straight(length=400.0, width=5.0):
    s = np.linspace(0.0, length, 201)
    xy = np.column_stack([s, np.zeros_like(s)])
    return Track.from_centerline("straight", xy, np.full(s.size, width), np.full(s.size, width),
                                 closed=False)


def test_features_geometry_on_a_straight():
    ref = _straight()
    xi = features(np.array([50.0]), np.array([1.0]), np.array([0.1]), np.array([20.0]), ref,
                  lambda s: np.full(np.shape(s), 25.0))
    look = max(8.0, 0.6 * 20.0)
    # waypoint (50 + look, 0) seen from (50, 1) with heading 0.1
    d = np.array([look, -1.0])
    c, s = np.cos(0.1), np.sin(0.1)
    np.testing.assert_allclose(xi[0, :2], [c * d[0] + s * d[1], -s * d[0] + c * d[1]], atol=1e-6)
    np.testing.assert_allclose(xi[0, 2:], [-0.1, 20.0, 25.0], atol=1e-9)


def _obs(e1=0.0):
    state = np.array([50.0, e1, 0.0, 20.0, 0.0, 0.0, 0.02])
    return Observation(t=1.0, state=state, s=50.0, e1=e1, e2=0.0)


def test_le_only_counts_a_fallback_instead_of_raising(tmp_path):
    ref = _straight()
    speed = lambda s: np.full(np.shape(s), 20.0)
    _nan_onnx(tmp_path / "nan.onnx")
    ctrl = LEOnlyController(ref, speed, tmp_path / "nan.onnx")
    plans = [ctrl.plan(_obs()) for _ in range(3)]
    assert all(p.info["fallback"] for p in plans)
    assert plans[-1].info["fallback_cycles"] == 3
    np.testing.assert_allclose(plans[-1].u, [[0.02, -1.0]])     # steering held, braking
    good = LEOnlyController(ref, speed, lambda xi: np.tile([0.5, 0.3], (len(xi), 1)))
    p = good.plan(_obs())
    assert not p.info["fallback"] and p.start_on_arrival
    np.testing.assert_allclose(p.u, [[0.4, 0.3]])                # clipped to delta_max


def test_shipped_policy_loads_and_is_small():
    assert SHIPPED_POLICY.is_file()
    assert SHIPPED_POLICY.stat().st_size < 100_000
    pol = load_policy()
    out = pol(np.array([[15.0, 0.0, 0.0, 30.0, 30.0], [15.0, 2.0, 0.1, 30.0, 30.0]]))
    assert out.shape == (2, 2) and np.all(np.isfinite(out))
    assert out[1, 0] > out[0, 0]          # a waypoint further left steers more to the left
