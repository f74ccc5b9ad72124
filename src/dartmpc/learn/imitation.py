"""Imitation learning of the Plan B black-box policy (extra ``learn``: torch, onnx).

The paper's recipe: a fully connected network ``F(ξ) → [δ, p]`` trained with a squared loss on
samples ``(ξ_i, u_i)`` of an MPC demonstrator driving a **delay-free** simulation. We add
DAgger-style aggregation (Ross et al. 2011): after the first behaviour-cloning round the policy
drives (with the demonstrator labelling every state it visits), which removes the
compounding-error drift of pure behaviour cloning.

The network normalises its inputs and scales its outputs internally (``tanh`` onto the
demonstrated command range within the limits), so the exported ONNX model maps raw features
to raw commands.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.learned.policy import N_FEATURES, N_OUTPUTS
from dartmpc.errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """Network size and optimiser settings (the defaults reproduce the shipped policy)."""

    hidden: tuple[int, ...] = (64, 64)
    epochs: int = 300
    batch_size: int = 256
    lr: float = 3e-3
    weight_decay: float = 1e-5
    steer_weight: float = 4.0    # loss weight of δ relative to p (both per label variance)
    seed: int = 0


def _torch():
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise ConfigError("training needs the 'learn' extra (pip install 'dartmpc[learn]')") from exc
    return torch


def build_mlp(mean: NDArray, std: NDArray, out_lo: NDArray, out_hi: NDArray,
              hidden: tuple[int, ...]):
    """MLP with built-in input normalisation; ``tanh`` outputs mapped onto
    ``[out_lo, out_hi]`` (per command)."""
    torch = _torch()
    nn = torch.nn

    class PolicyNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
            self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
            lo = torch.as_tensor(out_lo, dtype=torch.float32)
            hi = torch.as_tensor(out_hi, dtype=torch.float32)
            self.register_buffer("centre", 0.5 * (hi + lo))
            self.register_buffer("spread", 0.5 * (hi - lo))
            layers: list[Any] = []
            width = N_FEATURES
            for h in hidden:
                layers += [nn.Linear(width, h), nn.Tanh()]
                width = h
            layers.append(nn.Linear(width, N_OUTPUTS))
            self.body = nn.Sequential(*layers)

        def forward(self, xi):
            return self.centre + self.spread * torch.tanh(self.body((xi - self.mean) / self.std))

    return PolicyNet()


def train_policy(xi: NDArray, u: NDArray, out_scale: NDArray, cfg: TrainConfig = TrainConfig(),
                 init: Any = None, log: Callable[[str], None] | None = None,
                 history: list[float] | None = None):
    """Fit the MLP to ``(xi (n, 5), u (n, 2))``; returns the torch module (eval mode).

    ``out_scale`` = [δ_max (rad), 1]: the command limits; the outputs are bounded by the
    demonstrated range within them (the policy never brakes or steers harder than its
    demonstrator did). ``init``: a module to continue from; ``history``: a list that receives
    the weighted mean squared error of every epoch (the label-variance-normalised loss).
    Deterministic for a given seed (single-threaded torch).
    """
    torch = _torch()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    xi = np.asarray(xi, dtype=np.float32)
    u = np.asarray(u, dtype=np.float32)
    if xi.ndim != 2 or xi.shape[1] != N_FEATURES or u.shape != (xi.shape[0], N_OUTPUTS):
        raise ConfigError(f"training data shapes {xi.shape}, {u.shape}: expected (n, 5), (n, 2)")
    mean, std = xi.mean(axis=0), xi.std(axis=0) + 1e-3
    lim = np.asarray(out_scale, dtype=np.float32)
    lo, hi = np.maximum(u.min(axis=0), -lim), np.minimum(u.max(axis=0), lim)
    hi = np.maximum(hi, lo + 1e-3)
    net = init if init is not None else build_mlp(mean, std, lo, hi, cfg.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    X, Y = torch.as_tensor(xi), torch.as_tensor(u)
    # squared errors in units of each label's variance: δ (~0.01 rad) would otherwise be
    # swamped by p (~0.5), yet 0.005 rad of steering bias is 5 m/s² of lateral acceleration
    # at 50 m/s
    w = torch.as_tensor(np.array([cfg.steer_weight, 1.0]) / (u.var(axis=0) + 1e-8),
                        dtype=torch.float32)
    gen = torch.Generator().manual_seed(cfg.seed)
    net.train()
    for epoch in range(cfg.epochs):
        perm = torch.randperm(X.shape[0], generator=gen)
        total = 0.0
        for i in range(0, X.shape[0], cfg.batch_size):
            idx = perm[i:i + cfg.batch_size]
            loss = (((net(X[idx]) - Y[idx]) ** 2) * w).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if history is not None:
            history.append(total / X.shape[0])
        if log is not None and (epoch % 50 == 0 or epoch == cfg.epochs - 1):
            log(f"epoch {epoch:4d}  loss {total / X.shape[0]:.3e}")
    return net.eval()


def export_onnx(net: Any, path: str | Path) -> Path:
    """Export the policy to ONNX (dynamic batch size); returns the path."""
    torch = _torch()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, N_FEATURES)
    torch.onnx.export(net, (dummy,), str(p), input_names=["xi"], output_names=["u"],
                      dynamic_axes={"xi": {0: "n"}, "u": {0: "n"}}, opset_version=17,
                      dynamo=False)
    return p
