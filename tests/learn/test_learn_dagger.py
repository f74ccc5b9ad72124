"""Imitation learning: deterministic training, faithful ONNX export, demonstration harness."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from dartmpc.control.base import Observation, Plan
from dartmpc.control.policy import OnnxPolicy, TorchPolicy
from dartmpc.learn.dagger import DemoConfig, DemoController, collect
from dartmpc.learn.imitation import TrainConfig, export_onnx, train_policy

SMALL = TrainConfig(hidden=(16, 16), epochs=40, batch_size=64, lr=1e-2)


def _data(n=600, seed=0):
    rng = np.random.default_rng(seed)
    xi = np.column_stack([rng.uniform(5, 30, n), rng.uniform(-3, 3, n), rng.uniform(-.3, .3, n),
                          rng.uniform(10, 40, n), rng.uniform(10, 40, n)])
    u = np.column_stack([np.clip(0.1 * xi[:, 1] + 0.5 * xi[:, 2], -0.4, 0.4),
                         np.clip(0.1 * (xi[:, 4] - xi[:, 3]), -1, 1)])
    return xi, u


def test_training_is_deterministic_and_fits():
    xi, u = _data()
    a = train_policy(xi, u, np.array([0.4, 1.0]), SMALL)
    b = train_policy(xi, u, np.array([0.4, 1.0]), SMALL)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    pred = TorchPolicy(a)(xi)
    mse = ((pred - u) ** 2).mean(axis=0)
    base = u.var(axis=0)
    assert np.all(mse < 0.05 * base)          # far better than predicting the mean


def test_onnx_export_matches_torch(tmp_path):
    xi, u = _data(200)
    net = train_policy(xi, u, np.array([0.4, 1.0]), TrainConfig(hidden=(8,), epochs=3))
    path = export_onnx(net, tmp_path / "p.onnx")
    assert path.stat().st_size < 20_000
    np.testing.assert_allclose(OnnxPolicy(path)(xi), TorchPolicy(net)(xi), atol=1e-5)


class _Expert:
    name = "stub"

    def __init__(self):
        self.calls = 0

    def reset(self, seed):
        self.calls = 0

    def plan(self, obs):
        self.calls += 1
        return Plan(t_start=obs.t, dt=0.05, u=np.array([[0.1, 0.5], [0.0, 0.0]]),
                    info={"fallback": False})

    def observe_compute_time(self, t_c):
        pass

    def compute_bound(self):
        return 0.0

    def feedback_state(self, obs):
        return obs.state


def test_demo_controller_labels_with_the_expert_and_drives_with_the_policy():
    from dartmpc.track import Track

    s = np.linspace(0, 300, 101)
    ref = Track.from_centerline("straight", np.column_stack([s, 0 * s]), 5.0, 5.0, closed=False)
    demo = DemoController(_Expert(), ref, lambda q: np.full(np.shape(q), 20.0),
                          policy=lambda xi: np.tile([-0.2, 0.1], (len(xi), 1)), beta=0.0)
    obs = Observation(t=0.0, state=np.array([50.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0]),
                      s=50.0, e1=0.0, e2=0.0)
    plan = demo.plan(obs)
    np.testing.assert_allclose(plan.u, [[-0.2, 0.1]])     # the policy drives (beta = 0)
    xi, u = demo.dataset()
    np.testing.assert_allclose(u, [[0.1, 0.5]])           # the expert labels
    assert xi.shape == (1, 5) and xi[0, 3] == 20.0 and xi[0, 4] == 20.0


def test_collect_short_delay_free_run():
    cfg = DemoConfig(tracks=("dart-short",), expert="pure-pursuit", t_max=2.0)
    xi, u, m = collect("dart-short", cfg=cfg)
    assert len(xi) == pytest.approx(2.0 / cfg.cycle_period, abs=2)
    assert xi.shape[1] == 5 and u.shape == (len(xi), 2) and np.all(np.isfinite(xi))
    assert m["stop_reason"] == "t_max" and m["sim_time_s"] == pytest.approx(2.0, abs=0.02)
    assert np.all(np.abs(u[:, 0]) <= 0.4 + 1e-9)
