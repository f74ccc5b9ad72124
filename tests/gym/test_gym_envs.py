"""The Gymnasium environments: registry, check_env, seeding, the same closed loop as the CLI,
termination semantics."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import dartmpc.gym as dg
from dartmpc.errors import ConfigError, ScenarioError
from dartmpc.sim.run import run_scenario


def test_every_builtin_scenario_is_registered():
    ids = {i for i in gym.registry if i.startswith("dartmpc/")}
    assert ids == set(dg.ENVIRONMENTS)
    assert set(dg.ENVIRONMENTS.values()) == {"lap", "static-obstacle", "sudden-braking",
                                             "overtake-turn"}


@pytest.mark.parametrize("env_id", sorted(dg.ENVIRONMENTS))
def test_check_env_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, t_max=2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # a warning of the checker fails the test
        check_env(env.unwrapped)
    assert env.unwrapped.scenario.compute_delay == "paper"
    assert env.unwrapped.actuation_delay == 0.03


def _rollout(env, agent, seed, n):
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    rewards, t_c = [], []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(agent(obs))
        rows.append(obs)
        rewards.append(r)
        t_c.append(info["t_c"])
        if term or trunc:
            break
    return np.array(rows), np.array(rewards), np.array(t_c)


@pytest.fixture(scope="module")
def short_lap():
    return gym.make("dartmpc/racing-lap-v0", track="dart-short", t_max=5.0)


def test_same_seed_same_rollout_other_seed_other_delays(short_lap):
    agent = dg.PolicyAgent(delta_max=short_lap.unwrapped.delta_max)
    a = _rollout(short_lap, agent, 3, 40)
    b = _rollout(short_lap, agent, 3, 40)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    c = _rollout(short_lap, agent, 4, 40)
    assert not np.array_equal(a[2], c[2])           # other computation-delay samples
    assert np.all((a[2] > 0) & (a[2] <= 0.1 + 1e-12))   # the paper model: ticks, clipped 0.1 s


def test_env_with_the_shipped_policy_is_the_cli_le_only_run(short_lap):
    """The env is the CLI's closed loop: the policy as an agent reproduces ``dartmpc run lap
    --controller le-only`` (same seed) up to the float32 rounding of the action."""
    agent = dg.PolicyAgent(delta_max=short_lap.unwrapped.delta_max)
    obs, _ = short_lap.reset(seed=1)
    while True:
        obs, _, term, trunc, info = short_lap.step(agent(obs))
        if term or trunc:
            break
    # the policy alone leaves the track within the 5 s (the footprint wholly outside ends it)
    assert info["stop_reason"] in ("t_max", "off track") and (term or trunc)
    env_m = info["metrics"]
    cli = run_scenario("lap", overrides={"track": "dart-short", "controller": "le-only",
                                         "compute_delay": "paper", "actuation_delay": 0.03,
                                         "seed": 1, "t_max": 5.0}, progress=False)
    assert info["stop_reason"] == cli["stop_reason"]
    assert env_m["counters"]["cycles"] == cli["counters"]["cycles"]
    assert env_m["sim_time_s"] == cli["sim_time_s"]
    for key in ("rms_e1_m", "max_abs_e1_m", "mean_speed_mps"):
        assert env_m[key] == pytest.approx(cli[key], abs=1e-5)
    assert env_m["delay_bound"] == cli["delay_bound"]   # same t_c samples, bound 0


def test_leaving_the_track_terminates_with_the_crash_penalty():
    env = gym.make("dartmpc/racing-lap-v0", track="dart-short", t_max=20.0)
    env.reset(seed=0)
    total = 0.0
    while True:   # straight ahead at full drive: off at the first corner
        _, r, term, trunc, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
        total += r
        if term or trunc:
            break
    assert term and not trunc and info["stop_reason"] == "off track"
    assert info["metrics"]["boundary_violations"] >= 1 and not info["metrics"]["completed"]
    assert r < -dg.RewardConfig().crash / 2
    with pytest.raises(ConfigError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_non_finite_action_brakes_and_counts_a_fallback(short_lap):
    obs, _ = short_lap.reset(seed=0)
    v0 = obs[3]
    for _ in range(30):
        obs, _, _, _, info = short_lap.step(np.array([np.nan, 0.0], dtype=np.float32))
        assert info["fallback"]
    assert obs[3] < v0 - 3.0   # braked


def test_bad_scenario_overrides_are_typed_errors():
    with pytest.raises(ScenarioError, match="unknown key"):
        gym.make("dartmpc/racing-lap-v0", tyres="soft")
    with pytest.raises(ConfigError, match="hold_s"):
        gym.make("dartmpc/racing-lap-v0", hold_s=0.0)
