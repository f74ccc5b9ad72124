"""Black-box learned policies for Plan B: features, adapters (ONNX, callable, torch), validation.

A policy maps the paper's features ``ξ = [δx, δy, δθ, v_ego, v_target]`` to commands
``[δ (rad), p (−1..1)]``. It never needs to know about delays: Plan B's guard does that.

Features (:func:`features`) of an ego pose relative to a reference line (the racing line):
the target waypoint lies ``lookahead(v) = max(min_lookahead, lookahead_time · v)`` metres ahead
along the line from the ego's projection; ``(δx, δy)`` is its position in the ego body frame
(m, x forward, y left), ``δθ`` its heading minus the ego heading (rad, wrapped), ``v_ego`` the
ego speed and ``v_target`` the line's speed profile at the waypoint (m/s).

Adapters all expose ``__call__(xi: (n, 5)) -> (n, 2)`` and raise :class:`PolicyError` for a
file that cannot be loaded or a model whose input/output shapes are wrong. Outputs that are not
finite are reported by :func:`checked_call` (the guard counts a fallback instead of crashing).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from dartmpc.angles import wrap_angle
from dartmpc.errors import PolicyError

N_FEATURES, N_OUTPUTS = 5, 2

#: The policy shipped with dartmpc (trained by ``dartmpc train-policy``).
SHIPPED_POLICY = Path(__file__).resolve().parents[2] / "data" / "policy.onnx"


class Policy(Protocol):
    """A black-box policy: features (n, 5) → commands (n, 2)."""

    def __call__(self, xi: NDArray) -> NDArray: ...


@dataclass(frozen=True)
class FeatureConfig:
    """Look-ahead of the target waypoint: ``max(min_lookahead, lookahead_time * v)`` (m)."""

    lookahead_time: float = 0.6   # s
    min_lookahead: float = 8.0    # m


#: The default feature configuration (the shipped policy's).
DEFAULT_FEATURES = FeatureConfig()


def features(s: NDArray, e1: NDArray, e2: NDArray, v: NDArray, reference: Any,
             speed_at: Callable[[NDArray], NDArray], cfg: FeatureConfig = DEFAULT_FEATURES
             ) -> NDArray:
    """ξ (n, 5) for ego poses given in the reference line's Frenet frame (vectorised).

    ``s`` (m), ``e1`` (m, + left), ``e2`` heading error (rad), ``v`` speed (m/s);
    ``reference`` a Track (the racing line), ``speed_at(s)`` its speed profile.
    """
    s, e1, e2, v = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (s, e1, e2, v))
    ego = reference.to_cartesian(s, e1)
    psi = np.asarray(reference.heading(s)) + e2
    s_wp = reference.wrap(s + np.maximum(cfg.min_lookahead, cfg.lookahead_time * v))
    wp = reference.position(s_wp)
    d = wp - ego
    c, sn = np.cos(psi), np.sin(psi)
    dx = c * d[:, 0] + sn * d[:, 1]
    dy = -sn * d[:, 0] + c * d[:, 1]
    dth = wrap_angle(np.asarray(reference.heading(s_wp)) - psi)
    return np.column_stack([dx, dy, dth, v, np.asarray(speed_at(s_wp), dtype=float)])


class CallablePolicy:
    """Wrap a Python callable ``f(xi (n, 5)) -> (n, 2)`` (or a per-row ``f(xi (5,)) -> (2,)``)."""

    def __init__(self, fn: Callable[[NDArray], Any]) -> None:
        if not callable(fn):
            raise PolicyError(f"policy {fn!r} is not callable")
        self.fn = fn

    def __call__(self, xi: NDArray) -> NDArray:
        xi = _as_float32(xi)
        try:
            out = np.asarray(self.fn(xi), dtype=float)
        except Exception as exc:  # a black box may fail in any way
            raise PolicyError(f"callable policy failed ({type(exc).__name__}: {exc})") from exc
        if out.shape == (N_OUTPUTS,) and xi.shape[0] == 1:
            out = out.reshape(1, N_OUTPUTS)
        return _check_shape(out, xi.shape[0], "callable policy")


class OnnxPolicy:
    """An ONNX model run with ONNX Runtime (one float input (n, 5), first output (n, 2))."""

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        p = Path(path)
        if not p.is_file():
            raise PolicyError(f"policy file {p}: no such file")
        try:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = 1
            opts.inter_op_num_threads = 1
            self.session = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise PolicyError(f"policy file {p}: not a loadable ONNX model "
                              f"({type(exc).__name__})") from exc
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or not outputs:
            raise PolicyError(f"policy file {p}: expected one input and an output, got "
                              f"{len(inputs)} inputs and {len(outputs)} outputs")
        shape = inputs[0].shape
        if len(shape) != 2 or (isinstance(shape[1], int) and shape[1] != N_FEATURES):
            raise PolicyError(f"policy file {p}: input shape {shape}, expected [n, {N_FEATURES}]")
        self.input_name = inputs[0].name
        self.path = p
        self(np.zeros((1, N_FEATURES)))  # shape check of the output on a probe input
        self.mlp = _read_mlp(p)

    def __call__(self, xi: NDArray) -> NDArray:
        x = _as_float32(xi)
        try:
            out = self.session.run(None, {self.input_name: x})[0]
        except Exception as exc:
            raise PolicyError(f"policy {self.path}: inference failed ({type(exc).__name__})") from exc
        return _check_shape(np.asarray(out, dtype=float), x.shape[0], f"policy {self.path}")


@dataclass(frozen=True)
class MLPWeights:
    """A tanh MLP read from an ONNX graph, float32, for a compiled evaluation
    (:func:`dartmpc.control.model.kernels.mlp_forward`): ``u = centre + spread · tanh(… tanh(W_1 (ξ −
    mean) / std + b_1) …)``. ``dims`` the layer widths ``[5, …, 2]``, ``wflat`` per layer its
    ``W`` (n_out, n_in) row-major, then ``b``."""

    dims: NDArray
    wflat: NDArray
    mean: NDArray
    std: NDArray
    spread: NDArray
    centre: NDArray

    def __call__(self, xi: NDArray) -> NDArray:
        """The same function in numpy (float32), rows of ``xi`` (n, 5) -> (n, 2)."""
        h = (np.asarray(xi, dtype=np.float32) - self.mean) / self.std
        off = 0
        for n_in, n_out in zip(self.dims[:-1], self.dims[1:]):
            W = self.wflat[off:off + n_in * n_out].reshape(n_out, n_in)
            b = self.wflat[off + n_in * n_out:off + n_in * n_out + n_out]
            h = np.tanh(h @ W.T + b)
            off += n_in * n_out + n_out
        return (self.centre + self.spread * h).astype(float)


def _read_mlp(path: Path) -> MLPWeights | None:
    """The graph ``Sub(ξ, mean), Div(·, std), (Gemm(transB=1), Tanh)+, Mul(spread, ·),
    Add(centre, ·)`` of an ONNX file as :class:`MLPWeights` (what ``dartmpc train-policy``
    exports); None for any other graph or without the ``onnx`` package (then only ONNX Runtime
    evaluates the policy)."""
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError:
        return None
    try:
        model = onnx.load(str(path))
    except Exception:  # noqa: BLE001 - unreadable here: ONNX Runtime still runs it
        return None
    g = model.graph
    init = {t.name: numpy_helper.to_array(t).astype(np.float32) for t in g.initializer}
    nodes = list(g.node)
    ops = [n.op_type for n in nodes]
    if (len(nodes) < 6 or ops[:2] != ["Sub", "Div"] or ops[-2:] != ["Mul", "Add"]
            or ops[2:-2] != ["Gemm", "Tanh"] * ((len(ops) - 4) // 2) or len(ops) % 2):
        return None

    def const(node, other: str) -> NDArray | None:
        names = [i for i in node.input if i != other]
        return init.get(names[0]) if len(names) == 1 else None

    x = g.input[0].name
    mean, prev = const(nodes[0], x), nodes[0].output[0]
    if nodes[0].input[0] != x or nodes[1].input[0] != prev:
        return None
    std, prev = const(nodes[1], prev), nodes[1].output[0]
    dims, flat = [N_FEATURES], []
    for gemm, tanh in zip(nodes[2:-2:2], nodes[3:-2:2]):
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in gemm.attribute}
        if (gemm.input[0] != prev or len(gemm.input) != 3 or attrs.get("transB") != 1
                or attrs.get("transA", 0) != 0 or attrs.get("alpha", 1.0) != 1.0
                or attrs.get("beta", 1.0) != 1.0 or tanh.input[0] != gemm.output[0]):
            return None
        W, b = init.get(gemm.input[1]), init.get(gemm.input[2])
        if W is None or b is None or W.ndim != 2 or W.shape[1] != dims[-1] or b.shape != W.shape[:1]:
            return None
        dims.append(W.shape[0])
        flat += [W.reshape(-1), b]
        prev = tanh.output[0]
    spread, prev2 = const(nodes[-2], prev), nodes[-2].output[0]
    centre = const(nodes[-1], prev2)
    if nodes[-1].output[0] != g.output[0].name or prev not in nodes[-2].input:
        return None
    parts = (mean, std, spread, centre)
    if any(a is None for a in parts) or dims[-1] != N_OUTPUTS:
        return None
    mean, std, spread, centre = (np.broadcast_to(a, (n,)).astype(np.float32)
                                 for a, n in zip(parts, (N_FEATURES,) * 2 + (N_OUTPUTS,) * 2))
    return MLPWeights(np.asarray(dims, dtype=np.int64), np.concatenate(flat), mean, std, spread,
                      centre)


class TorchPolicy:
    """A ``torch.nn.Module`` mapping (n, 5) float32 tensors to (n, 2) (extra ``learn``)."""

    def __init__(self, module: Any) -> None:
        import torch

        if not isinstance(module, torch.nn.Module):
            raise PolicyError(f"{module!r} is not a torch.nn.Module")
        self.module = module.eval()
        self._torch = torch

    def __call__(self, xi: NDArray) -> NDArray:
        x = self._torch.as_tensor(_as_float32(xi))
        try:
            with self._torch.no_grad():
                out = self.module(x).cpu().numpy()
        except Exception as exc:  # e.g. a module expecting another input width
            raise PolicyError(f"torch policy failed ({type(exc).__name__}: {exc})") from exc
        return _check_shape(np.asarray(out, dtype=float), x.shape[0], "torch policy")


def _as_float32(xi: NDArray) -> NDArray:
    """Features as float32 (n, 5); values beyond float32's range (a diverged rollout) -> PolicyError."""
    x = np.asarray(xi, dtype=float).reshape(-1, N_FEATURES)
    if not np.all(np.abs(x) < 1e30):
        raise PolicyError("policy features are not finite (diverged state)")
    return x.astype(np.float32)


def _check_shape(out: NDArray, n: int, who: str) -> NDArray:
    if out.shape != (n, N_OUTPUTS):
        raise PolicyError(f"{who} returned shape {out.shape}, expected ({n}, {N_OUTPUTS})")
    return out


def load_policy(policy: Any = None) -> Policy:
    """An adapter for ``policy``: None (the shipped ONNX file), a path, a callable or a module."""
    if policy is None:
        return OnnxPolicy(SHIPPED_POLICY)
    if isinstance(policy, (str, Path)):
        return OnnxPolicy(policy)
    try:
        import torch

        if isinstance(policy, torch.nn.Module):
            return TorchPolicy(policy)
    except ImportError:
        pass
    if isinstance(policy, (CallablePolicy, OnnxPolicy, TorchPolicy)):
        return policy
    return CallablePolicy(policy)


def checked_call(policy: Policy, xi: NDArray) -> NDArray | None:
    """Commands (n, 2) or None when the policy fails or returns non-finite values."""
    try:
        out = policy(xi)
    except PolicyError:
        return None
    return out if np.all(np.isfinite(out)) else None
