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

from dartmpc.errors import PolicyError

N_FEATURES, N_OUTPUTS = 5, 2

#: The policy shipped with dartmpc (trained by ``dartmpc train-policy``).
SHIPPED_POLICY = Path(__file__).resolve().parents[1] / "data" / "policy.onnx"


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
    dth = np.angle(np.exp(1j * (np.asarray(reference.heading(s_wp)) - psi)))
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

    def __call__(self, xi: NDArray) -> NDArray:
        x = _as_float32(xi)
        try:
            out = self.session.run(None, {self.input_name: x})[0]
        except Exception as exc:
            raise PolicyError(f"policy {self.path}: inference failed ({type(exc).__name__})") from exc
        return _check_shape(np.asarray(out, dtype=float), x.shape[0], f"policy {self.path}")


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
