"""Plan B guard per-cycle time: policy rollout + guard QP, vs the policy alone (le-only).

States along the default circuit's racing line (perturbed laterally, seeded) are fed to
:class:`~dartmpc.control.controllers.plan_b.PlanBController` (compensation ``full``, the shipped ONNX
policy) and to :class:`~dartmpc.control.controllers.plan_b.LEOnlyController` in the same process.
Prints ONE JSON line: medians / p99s (ms) of the rollout, the QP, the whole cycle, the
baseline (le-only cycle) and the ratio of the medians.

    .venv/bin/python benchmarks/bench_guard.py [--cycles 300]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from dartmpc.control.base import Observation
    from dartmpc.control.controllers.plan_b import (
        LEOnlyController,
        PlanBController,
        policy_speed_profile,
    )
    from dartmpc.control.learned.guard import policy_rollout
    from dartmpc.control.model.dynamics import ControllerParams, state_from_plant
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track import DEFAULT_TRACK, load_track
    from dartmpc.vehicle import RACE_CAR, identify_all, initial_state

    line = compute_racing_line(load_track(DEFAULT_TRACK), vehicle=RACE_CAR)
    ref = line.as_reference()
    params = ControllerParams.from_identification(identify_all(RACE_CAR))
    speed_at = policy_speed_profile(line, RACE_CAR)
    pb = PlanBController(ref, speed_at, params, compensation="full", t_a=0.03)
    le = LEOnlyController(ref, speed_at, delta_max=params.delta_max)
    rng = np.random.default_rng(args.seed)
    s_all = np.sort(rng.uniform(0.0, ref.length, args.cycles))
    t_roll, t_qp, t_cycle, t_le = [], [], [], []
    for k, s in enumerate(s_all):
        e = rng.uniform(-0.5, 0.5)
        x, y = np.asarray(ref.to_cartesian(np.array([s]), np.array([e]))).reshape(2)
        psi = float(ref.heading(s)) + rng.uniform(-0.03, 0.03)
        state = initial_state(float(x), float(y), psi, float(speed_at(s)))
        xc = state_from_plant(state, ref)
        obs = Observation(t=0.05 * k, state=state, s=float(xc[5]), e1=float(xc[0]),
                          e2=float(xc[2]))
        w = time.perf_counter()
        le.plan(obs)
        t_le.append((time.perf_counter() - w) * 1e3)
        w = time.perf_counter()
        policy_rollout(pb.solver.policy, xc, pb.solver.N, pb.solver.dt, pb.solver.model, ref,
                       speed_at)
        t_roll.append((time.perf_counter() - w) * 1e3)
        pb._prev = None   # independent states: no shifted previous plan
        w = time.perf_counter()
        plan = pb.plan(obs)
        t_cycle.append((time.perf_counter() - w) * 1e3)
        pb.observe_compute_time(0.02)
        t_qp.append(float(plan.info.get("qp_ms") or 0.0))
    out = {"bench": "guard", "cycles": args.cycles, "horizon": pb.solver.N,
           "rollout_ms": _stats(t_roll), "qp_ms": _stats(t_qp), "cycle_ms": _stats(t_cycle),
           "baseline_le_only_ms": _stats(t_le),
           "ratio_cycle_vs_le_only": float(np.median(t_cycle) / np.median(t_le)),
           "fallback_cycles": int(plan.info["fallback_cycles"])}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
