"""Imitation learning: deterministic training, faithful ONNX export, demonstration harness."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from hypothesis import given
from hypothesis import strategies as st

from dartmpc.control.base import Observation, Plan
from dartmpc.control.learned.policy import OnnxPolicy, TorchPolicy
from dartmpc.errors import ConfigError
from dartmpc.learn.dagger import DemoConfig, DemoController, _score, collect, perturbed_start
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


def test_demo_controller_queries_the_expert_every_cycle_whoever_drives():
    from dartmpc.track import Track

    s = np.linspace(0, 300, 101)
    ref = Track.from_centerline("straight", np.column_stack([s, 0 * s]), 5.0, 5.0, closed=False)
    expert = _Expert()
    demo = DemoController(expert, ref, lambda q: np.full(np.shape(q), 20.0),
                          policy=lambda xi: np.tile([-0.2, 0.1], (len(xi), 1)), beta=0.5,
                          rng=np.random.default_rng(3))
    for k in range(40):
        obs = Observation(t=0.05 * k, state=np.array([50.0 + k, 0.0, 0.0, 20.0, 0, 0, 0]),
                          s=50.0 + k, e1=0.0, e2=0.0)
        demo.plan(obs)
    xi, u = demo.dataset()
    assert expert.calls == 40 and len(xi) == 40          # labelled at every visited state
    assert 5 < demo.policy_cycles < 35                    # β = 0.5 mixes both drivers
    np.testing.assert_allclose(u, np.tile([0.1, 0.5], (40, 1)))


@given(psi=st.floats(-np.pi, np.pi), off=st.floats(-1.0, 1.0), dpsi=st.floats(-0.05, 0.05))
def test_perturbed_start_moves_left_of_the_heading(psi, off, dpsi):
    x0 = np.array([10.0, -4.0, psi, 30.0, 0.0, 0.1, 0.02])
    x = perturbed_start(x0, off, dpsi)
    d = x[:2] - x0[:2]
    left = np.array([-np.sin(psi), np.cos(psi)])
    assert d @ left == pytest.approx(off, abs=1e-12)
    assert np.hypot(*d) == pytest.approx(abs(off), abs=1e-12)
    assert x[2] == pytest.approx(psi + dpsi) and np.array_equal(x[3:], x0[3:])


def test_mpc_demonstrator_tracks_the_policy_speed_profile():
    from dartmpc.control.controllers.plan_b import PROFILE_BRAKE, PROFILE_GRIP
    from dartmpc.learn.dagger import EXPERT_BRAKE

    cfg = DemoConfig()
    assert cfg.expert == "plan-a"
    assert cfg.controller_config() == {"grip_scale": PROFILE_GRIP, "profile_brake": PROFILE_BRAKE,
                                       "profile_axles": False, "brake_limit": EXPERT_BRAKE,
                                       "saturating_tyres": False}
    assert EXPERT_BRAKE > PROFILE_BRAKE      # above the profile the expert brakes harder
    assert DemoConfig(expert="pure-pursuit").controller_config() == {}
    assert DemoConfig(expert_config={"tube": False}).controller_config() == {"tube": False}
    assert cfg.betas == tuple(0.5 ** i for i in range(len(cfg.betas)))
    with pytest.raises(ConfigError):
        DemoConfig(betas=(1.0, 1.5))


def test_round_selection_prefers_clean_completed_laps():
    def row(completed, viol, lap, t):
        return {"completed": completed, "boundary_violations": viol, "lap_time_s": lap,
                "sim_time_s": t}

    rows = [row(False, 3, None, 20.0), row(False, 1, None, 50.0), row(True, 2, 90.0, 92.0),
            row(True, 0, 99.0, 101.0), row(True, 0, 88.0, 90.0)]
    assert max(range(len(rows)), key=lambda i: _score(rows[i])) == 4
    assert _score(rows[1]) > _score(rows[0])


def test_shipped_policy_runs_with_onnx_runtime():
    from dartmpc.control.learned.policy import SHIPPED_POLICY, load_policy

    assert SHIPPED_POLICY.stat().st_size < 100_000
    pol = load_policy()
    xi = np.array([[20.0, 0.0, 0.0, 40.0, 40.0], [20.0, 3.0, 0.2, 40.0, 40.0],
                   [20.0, -3.0, -0.2, 40.0, 40.0], [20.0, 0.0, 0.0, 60.0, 30.0]])
    u = pol(xi)
    assert u.shape == (4, 2) and np.all(np.isfinite(u))
    assert np.all(np.abs(u[:, 0]) <= 0.4 + 1e-6) and np.all(np.abs(u[:, 1]) <= 1 + 1e-6)
    assert u[1, 0] > u[0, 0] > u[2, 0]          # steers towards a waypoint on its left
    assert u[3, 1] < u[0, 1]                    # brakes harder when faster than the target


class _StuckExpert(_Expert):
    """Falls back (no usable label) after its first plan, like an MPC stuck on its fallback."""

    def plan(self, obs):
        fresh = self.calls == 0
        self.calls += 1
        u = np.array([[0.05, 0.2]]) if fresh else np.array([[0.0, -1.0]])
        return Plan(t_start=obs.t, dt=0.05, u=u, info={"fallback": not fresh})


def test_demo_controller_never_labels_with_fallback_plans():
    from dartmpc.track import Track

    s = np.linspace(0, 300, 101)
    ref = Track.from_centerline("straight", np.column_stack([s, 0 * s]), 5.0, 5.0, closed=False)
    demo = DemoController(_StuckExpert(), ref, lambda q: np.full(np.shape(q), 20.0))
    demo.reset(7)
    for k in range(5):
        obs = Observation(t=0.05 * k, state=np.array([50.0 + k, 0.0, 0.0, 20.0, 0, 0, 0]),
                          s=50.0 + k, e1=0.0, e2=0.0)
        demo.plan(obs)
    xi, u = demo.dataset()
    assert demo.unlabelled == 4 and len(xi) == 1
    np.testing.assert_allclose(u, [[0.05, 0.2]])


@pytest.mark.slow
def test_shipped_policy_alone_laps_the_default_circuit_delay_free():
    from dartmpc.learn.dagger import evaluate_policy

    m = evaluate_policy(None)
    assert m["completed"] and m["boundary_violations"] == 0
    assert m["lap_time_s"] < 95.0 and m["rms_e1_m"] < 0.2


def test_overspeed_start_is_on_the_line_above_the_profile():
    from dartmpc.control.controllers.plan_b import policy_speed_profile
    from dartmpc.learn.dagger import _env, overspeed_start

    env = _env("dart-short", "pure-pursuit", {})
    speed_at = policy_speed_profile(env.racing_line, env.vehicle)
    ref = env.reference
    rng = np.random.default_rng(4)
    for _ in range(20):
        x0 = overspeed_start(env, speed_at, rng, (0.1, 0.3))
        s, e = (float(np.asarray(a).reshape(-1)[0]) for a in ref.to_frenet(x0[None, :2]))
        ratio = x0[3] / float(np.asarray(speed_at(np.array([s]))).reshape(-1)[0])
        assert abs(e) < 1e-6 and 1.1 - 1e-6 <= ratio <= 1.3 + 1e-6
        assert x0[5] == pytest.approx(x0[3] * float(ref.curvature(s)), rel=1e-6, abs=1e-9)
    with pytest.raises(ConfigError):
        DemoConfig(overspeed=(0.3, 0.1))


def test_overspeed_runs_label_the_expert_braking_harder_than_the_profile():
    cfg = DemoConfig(tracks=("dart-short",), overspeed_t=2.0)
    xi, u, m = collect("dart-short", seed=7, cfg=cfg, overspeed=True)
    assert m["sim_time_s"] == pytest.approx(2.0, abs=0.06) and len(xi) > 30
    over = xi[:, 3] > 1.05 * xi[:, 4]
    assert over[0]                                    # starts above v_target
    assert u[over, 1].min() < -0.5                    # expert brakes beyond the profile's 0.3
