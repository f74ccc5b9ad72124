"""DelaySafetyGuard: Plan B's guard around any agent's actions, at the paper's delays."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import dartmpc.gym as dg
from dartmpc.errors import ConfigError


def _episode(env, agent, seed=0, max_steps=None):
    """Final info (with the run's metrics so far) and the guard's per-step reports."""
    obs, _ = env.reset(seed=seed)
    guard = []
    while True:
        obs, _, term, trunc, info = env.step(agent(obs))
        guard.append(info.get("guard"))
        if term or trunc:
            return info, guard
        if max_steps is not None and len(guard) >= max_steps:
            return {**info, "metrics": env.unwrapped.metrics()}, guard


def _short(t_max=5.0):
    return gym.make("dartmpc/racing-lap-v0", track="dart-short", t_max=t_max)


def _left_lock(obs):
    return np.array([1.0, 1.0], dtype=np.float32)   # full left lock, full drive


def test_guard_keeps_a_reckless_agent_on_the_track():
    """An agent that always steers full left at full drive leaves the track at once; the
    guarded agent (mode full) stays inside for the whole episode."""
    alone, _ = _episode(_short(3.0), _left_lock)
    assert alone["metrics"]["boundary_violations"] >= 1
    env = dg.DelaySafetyGuard(_short(3.0))
    guarded, guard = _episode(env, _left_lock)
    m = guarded["metrics"]
    assert m["boundary_violations"] == 0 and m["max_violation_m"] == 0.0
    assert guarded["stop_reason"] == "t_max"
    assert any(abs(g["issued"][0] - g["proposed"][0]) > 0.1 for g in guard)   # it overrode


@pytest.mark.parametrize("mode", ["none", "computation", "full"])
def test_guard_modes_estimate_and_log_the_delay_bound(mode):
    env = dg.DelaySafetyGuard(_short(), compensation=mode)
    agent = dg.PolicyAgent(delta_max=env.unwrapped.delta_max)
    info, guard = _episode(env, agent, max_steps=25)
    m = info["metrics"]
    assert m["boundary_violations"] == 0 and m["fallback_cycles"] == 0
    assert all(g is not None and not g["fallback"] for g in guard)
    # the online bound covers t_c, in every mode (compute_bound is the estimator's bound also
    # in mode none, where the shift does not use it: dartmpc.control.delay_aware)
    assert m["delay_bound"]["coverage"] >= 0.8


def test_a_failing_agent_gets_guarded_braking_that_the_guard_knows_it_sent():
    """A non-finite action: the guard proposes braking with the steering held (counted as a
    fallback, as the env alone counts it) and sends it as its own plan, so its delay
    prediction and bound estimator see every plan that reached the buffer."""
    env = dg.DelaySafetyGuard(_short())
    agent = dg.PolicyAgent(delta_max=env.unwrapped.delta_max)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(agent(obs))
    v0, steps = float(obs[3]), 10
    for _ in range(30):
        obs, _, term, trunc, info = env.step(np.array([np.nan, 0.0], dtype=np.float32))
        steps += 1
        assert info["fallback"] and info["guard"]["agent_failed"]
        assert info["guard"]["proposed"][1] == -1.0
        assert not (term or trunc)
    assert float(obs[3]) < v0 - 3.0                                 # it braked
    m = env.unwrapped.metrics()
    assert m["boundary_violations"] == 0 and m["fallback_cycles"] >= 30
    assert env.controller.compensation.history.plans == steps       # none went past it


def test_guarded_env_same_seed_same_rollout_whatever_ran_before():
    env = dg.DelaySafetyGuard(_short())
    agent = dg.PolicyAgent(delta_max=env.unwrapped.delta_max)

    def obs_of(seed, n):
        obs, _ = env.reset(seed=seed)
        rows = [obs]
        for _ in range(n):
            obs = env.step(agent(obs))[0]
            rows.append(obs)
        return np.array(rows)

    first = obs_of(0, 20)
    obs_of(5, 10)
    assert np.array_equal(obs_of(0, 20), first)


def test_guard_refuses_other_envs_and_a_policy_of_its_own():
    with pytest.raises(ConfigError, match="dartmpc environment"):
        dg.DelaySafetyGuard(gym.make("CartPole-v1"))
    with pytest.raises(ConfigError, match="policy"):
        dg.DelaySafetyGuard(_short(), config={"policy": "x.onnx"})


@pytest.mark.slow
@pytest.mark.parametrize(("mode", "seed"), [("full", 0), ("full", 1), ("full", 2),
                                            ("computation", 1), ("none", 1)])
def test_shipped_policy_alone_leaves_the_track_guarded_it_laps_clean(mode, seed):
    """The issue's bar, at the paper's delays on dart-short: the shipped policy as an agent
    has boundary violations and no lap; wrapped in the guard it laps with 0 violations and
    no fallback, on every seed (measured: full laps 44.83-44.91 s on seeds 0-4; with equal
    tracking weights along the horizon only seed 2 of 0-2 was clean, see HELD_TRACK_TIME)."""
    alone_env = gym.make("dartmpc/racing-lap-v0", track="dart-short")
    agent = dg.PolicyAgent(delta_max=alone_env.unwrapped.delta_max)
    alone, _ = _episode(alone_env, agent, seed=seed)
    assert alone["metrics"]["boundary_violations"] > 0 and not alone["metrics"]["completed"]
    guarded, _ = _episode(dg.DelaySafetyGuard(gym.make("dartmpc/racing-lap-v0",
                                                        track="dart-short"),
                                              compensation=mode), agent, seed=seed)
    m = guarded["metrics"]
    assert m["completed"] and m["boundary_violations"] == 0 and m["fallback_cycles"] == 0, m
    assert m["lap_time_s"] < 47.0, m["lap_time_s"]     # measured 44.8-45.6 s


@pytest.mark.slow
def test_guard_in_sudden_braking_keeps_the_policy_on_the_road_and_clear():
    """sudden-braking at the paper's delays (seed 0): the shipped policy ignores the
    opponent and leaves the road; guarded (full) it brakes and swerves with 0 violations and
    0 collisions (measured: min gap 1.08 m; seeds 1-2 are not clean: docs/tuning.md,
    "Plan B")."""
    alone_env = gym.make("dartmpc/sudden-braking-v0")
    agent = dg.PolicyAgent(delta_max=alone_env.unwrapped.delta_max)
    alone, _ = _episode(alone_env, agent)
    assert alone["metrics"]["boundary_violations"] > 0
    guarded, _ = _episode(dg.DelaySafetyGuard(gym.make("dartmpc/sudden-braking-v0")), agent)
    m = guarded["metrics"]
    assert m["boundary_violations"] == 0 and m["collisions"] == 0 and m["min_gap_m"] > 1.0, m


def test_example_script_prints_the_table(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "examples" / "gym_guard.py"
    out = subprocess.run([sys.executable, str(script), "--seeds", "0", "--modes", "full",
                          "--t-max", "2"], capture_output=True, text=True, check=True).stdout
    rows = [r for r in out.splitlines() if r.startswith(("| policy alone", "| guarded, full"))]
    assert len(rows) == 2 and "| 0 | no | — | 0 | 0.00 | 0 | — | 0 |" in rows[1]   # 2 s, clean
