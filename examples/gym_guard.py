"""A learned policy alone vs. wrapped in Plan B's delay-aware guard, as Gymnasium agents.

The shipped ONNX policy (``PolicyAgent``) drives a dartmpc environment (default
``dartmpc/racing-lap-v0`` on ``dart-short``) at the paper's delays (computation delay
``paper``, t_a = 0.03 s) alone and inside ``DelaySafetyGuard`` in each compensation mode, for
a few seeds; prints one Markdown table row per run.

    python examples/gym_guard.py                       # dart-short, seeds 0-2, none/computation/full
    python examples/gym_guard.py --track dart-gp --seeds 0 --modes full
    python examples/gym_guard.py --env dartmpc/sudden-braking-v0 --seeds 0 --modes full
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import dartmpc.gym as dg


def episode(env: gym.Env, agent, seed: int) -> dict:
    """Run one episode; the final step's run metrics (CLI contract keys)."""
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(agent(obs))
        if terminated or truncated:
            return info["metrics"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="dartmpc/racing-lap-v0")
    ap.add_argument("--track", default=None,
                    help="circuit (default: dart-short for the racing lap, else the scenario's)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--modes", nargs="+", default=["none", "computation", "full"])
    ap.add_argument("--t-max", type=float, default=None, help="episode limit (s, sim time)")
    args = ap.parse_args()

    track = args.track or ("dart-short" if args.env == "dartmpc/racing-lap-v0" else None)

    def make() -> gym.Env:
        return gym.make(args.env, track=track, t_max=args.t_max)

    agents = [("policy alone", make)] + [
        (f"guarded, {m}", lambda m=m: dg.DelaySafetyGuard(make(), compensation=m))
        for m in args.modes]
    print("| agent | seed | lap completed | lap time (s) | boundary violations "
          "| max violation (m) | collisions | min gap (m) | guard fallback cycles |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, build in agents:
        env = build()
        agent = dg.PolicyAgent(delta_max=env.unwrapped.delta_max)
        for seed in args.seeds:
            m = episode(env, agent, seed)
            lap = "—" if m["lap_time_s"] is None else f"{m['lap_time_s']:.2f}"  # None at a goal
            gap = "—" if m["min_gap_m"] is None else f"{m['min_gap_m']:.2f}"
            print(f"| {name} | {seed} | {'yes' if m['completed'] else 'no'} | {lap} "
                  f"| {m['boundary_violations']} | {m['max_violation_m']:.2f} "
                  f"| {m['collisions']} | {gap} "
                  f"| {m['fallback_cycles'] if name != 'policy alone' else '—'} |", flush=True)


if __name__ == "__main__":
    main()
