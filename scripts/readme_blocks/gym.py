"""The README's Gymnasium block: the shipped policy alone vs wrapped in Plan B's delay-aware
guard (``dartmpc.gym.DelaySafetyGuard``) at the paper's delays, as ``examples/gym_guard.py``
runs it. (Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

#: (env id, its track, seeds, agents): the racing lap on dart-short over three seeds, the
#: sudden-braking road once
CASES = (("dartmpc/racing-lap-v0", "dart-short", (0, 1, 2),
          ("alone", "none", "computation", "full")),
         ("dartmpc/sudden-braking-v0", None, (0,), ("alone", "full")))
KEEP = ("finished", "off_track", "clean", "stop_reason", "lap_time_s", "goal_time_s",
        "boundary_violations", "max_violation_m", "collisions", "min_gap_m", "fallback_cycles")


def episode(env_id: str, track: str | None, agent: str, seed: int) -> dict[str, Any]:
    """One episode of the shipped policy, alone or guarded with compensation ``agent``."""
    import gymnasium as gym

    import dartmpc.gym as dg

    env = gym.make(env_id, **({"track": track} if track else {}))
    if agent != "alone":
        env = dg.DelaySafetyGuard(env, compensation=agent)
    policy = dg.PolicyAgent(delta_max=env.unwrapped.delta_max)
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            m = info["metrics"]
            env.close()
            return {"env": env_id, "track": track, "agent": agent, "seed": seed,
                    **{k: m.get(k) for k in KEEP}}


def run_gym(ctx) -> list[dict[str, Any]]:
    jobs = [(e, tr, a, s) for e, tr, seeds, agents in CASES for a in agents for s in seeds]
    with ProcessPoolExecutor(max_workers=ctx.workers) as pool:
        return list(pool.map(episode, *zip(*jobs)))


def _agent(a: str) -> str:
    return "policy alone" if a == "alone" else f"guarded, `{a}`"


def render_gym(data: list[dict[str, Any]]) -> str:
    rows = []
    for r in data:
        time_s = r["lap_time_s"] if r["env"] == "dartmpc/racing-lap-v0" else r["goal_time_s"]
        rows.append([f"`{r['env'].split('/')[1]}`" + (f" ({r['track']})" if r["track"] else ""),
                     _agent(r["agent"]), str(r["seed"]), fmt(r["finished"]),
                     fmt(r["off_track"]), fmt(r["clean"]), fmt(r["stop_reason"]),
                     fmt(time_s if r["finished"] else None, "{:.2f}"),
                     fmt(r["boundary_violations"]), fmt(r["max_violation_m"], "{:.2f}"),
                     fmt(None if r["min_gap_m"] is None else r["collisions"]),   # no opponents
                     fmt(r["min_gap_m"], "{:.2f}"),
                     fmt(r["fallback_cycles"]) if r["agent"] != "alone" else "—"])
    return md_table(["env", "agent", "seed", "finished", "off track", "clean", "stop",
                     "time (s)", "violations", "max violation (m)", "collisions",
                     "min gap (m)", "guard fallback cycles"], rows)


BLOCKS = [
    {"key": "gym-guard", "title": "The shipped policy alone vs guarded (Gymnasium)",
     "command": "python examples/gym_guard.py; python examples/gym_guard.py "
                "--env dartmpc/sudden-braking-v0 --seeds 0 --modes full",
     "run": run_gym, "render": render_gym, "expensive": True},
]
