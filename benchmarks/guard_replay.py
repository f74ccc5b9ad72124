"""Capture Plan B's guard QPs with collision rows from a closed-loop run and replay them.

The tool behind the collision-QP entries of ``docs/tuning.md``, "Plan B": A/B of OSQP settings
or a QP formulation on the same cycles in one process, without re-running the closed loop
(whose trajectory a changed solve would move).

``capture``: one closed-loop run (Plan B, full compensation, the paper's computation delay,
t_a = 30 ms, as ``bench_cycle.py``), every ``TubeMPC.solve`` of a QP with extra rows recorded
(its QPData, the primal warm start, whether the dual warm start was reset, and its result:
``ok``, ``iterations``, the steering/pedal plan ``u``) to a pickle.
``replay``: each capture's calls in order on fresh QPs, the warm-start chain as in the run,
main's configuration and each ``--set`` variant (``MPCConfig`` fields); per variant OSQP
iterations (sum / median / p99 / max), QP CPU ms, failed solves and the steering's largest
difference from the first variant's plans. Iterations are deterministic; the ms are the
machine's (compare variants of one process only).

Run: ``.venv/bin/python benchmarks/guard_replay.py capture overtake-turn --seed 0
--out /tmp/ot0.pkl`` then ``... replay /tmp/ot0.pkl --set 'eps_rel=3e-5'``. Captures are
pickles: replay only files you made.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

PAPER = {"compensation": "full", "compute_delay": "paper", "actuation_delay": 0.03,
         "controller": "plan-b"}


def capture(scenario: str, seed: int, vehicle: str, out: Path) -> dict[str, Any]:
    """Run ``scenario`` closed loop and pickle its collision-QP calls to ``out``."""
    from dartmpc.control.qp import tube_mpc as tm
    from dartmpc.sim.results import derive, evaluate
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import simulate

    calls: list[dict[str, Any]] = []
    solve = tm.TubeMPC.solve

    def recorded(self, d, warm_x=None, warm_u=None, warm_shift=0, time_limit=None):
        rec = None
        if self.cfg.max_extra_rows > 0 and d.extra_A is not None:
            rec = {"qp": id(self), "cfg": self.cfg, "d": d, "cold": self._y_prev is None,
                   "rate": self.rate_weight,   # the guard's speed-dependent R_rate
                   "warm_x": None if warm_x is None else np.array(warm_x, dtype=float),
                   "warm_u": None if warm_u is None else np.array(warm_u, dtype=float),
                   "warm_shift": int(warm_shift)}
        sol = solve(self, d, warm_x, warm_u, warm_shift, time_limit)
        if rec is not None:
            rec.update(ok=sol.ok, iterations=sol.iterations,
                       u=None if sol.u is None else np.array(sol.u, dtype=float))
            calls.append(rec)
        return sol

    sc = load_scenario(scenario).with_overrides({**PAPER, "seed": seed, "vehicle": vehicle})
    if sc.controller_config and Path(scenario).name.startswith("static-obstacle"):
        sc = dataclasses.replace(sc, controller_config={})   # its Plan A setting (e1_offset)
    tm.TubeMPC.solve = recorded
    try:
        env = prepare(sc)
        slog = simulate(env.plant, env.controller, env.delay, track=env.track,
                        reference=env.reference, x0=env.x0, config=env.config, rng=env.rng,
                        opponents=env.opponents)
    finally:
        tm.TubeMPC.solve = solve
    veh = env.vehicle
    res = evaluate(slog, derive(slog, env.track, env.reference, veh.length, veh.width,
                                env.opponents))
    out.write_bytes(pickle.dumps(calls))
    it = [c["iterations"] for c in calls]
    return {"capture": str(out), "calls": len(calls), "iterations_sum": int(sum(it)),
            "iterations_max": int(max(it, default=0)),
            **{k: res[k] for k in ("completed", "collisions", "boundary_violations",
                                   "fallback_cycles", "capped_cycles", "sim_time_s")}}


def replay(calls: list[dict[str, Any]], over: dict[str, Any]) -> list[tuple[Any, float]]:
    """(solution, QP CPU ms) of every call on fresh QPs of ``cfg`` with ``over`` replaced."""
    from dartmpc.control.qp.tube_mpc import TubeMPC

    qps: dict[int, TubeMPC] = {}
    out = []
    for c in calls:
        qp = qps.get(c["qp"])
        if qp is None:
            qp = qps[c["qp"]] = TubeMPC(dataclasses.replace(c["cfg"], **over))
        if c["cold"]:
            qp.reset_warm_start()
        if "R_rate" not in over and c.get("rate") is not None:
            qp.set_rate_weight(c["rate"])   # the weight of the run (a variant's R_rate: fixed)
        t0 = time.thread_time()
        sol = qp.solve(c["d"], c["warm_x"], c["warm_u"], c["warm_shift"])
        out.append((sol, (time.thread_time() - t0) * 1e3))
    return out


def _setting(text: str) -> tuple[str, Any]:
    from dartmpc.control.qp.tube_mpc import MPCConfig

    key, sep, value = text.partition("=")
    if not sep or key not in {f.name for f in dataclasses.fields(MPCConfig)}:
        raise argparse.ArgumentTypeError(f"expected MPCConfig_field=value, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError(f"value of {key} is not a JSON number / literal: "
                                         f"{value!r}") from None


def _summary(name: str, runs: list[tuple[Any, float]], ref: list[tuple[Any, float]]
             ) -> dict[str, Any]:
    it = np.array([s.iterations for s, _ in runs])
    ms = np.array([m for _, m in runs])
    steer = [float(np.abs(s.u[:, 0] - r.u[:, 0]).max())
             for (s, _), (r, _) in zip(runs, ref) if s.ok and r.ok]
    return {"variant": name, "failed": int(sum(not s.ok for s, _ in runs)),
            "iterations": {"sum": int(it.sum()), "median": float(np.median(it)),
                           "p99": float(np.percentile(it, 99)), "max": int(it.max()),
                           "top4": sorted(int(i) for i in it)[-4:]},
            "qp_cpu_ms": {"sum": round(float(ms.sum()), 1),
                          "p99": round(float(np.percentile(ms, 99)), 2),
                          "max": round(float(ms.max()), 2)},
            "steer_diff_max_rad": round(max(steer, default=0.0), 5)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture", help="run a scenario closed loop, pickle its collision QPs")
    c.add_argument("scenario", help="built-in scenario name or YAML path")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--vehicle", default="race-car")
    c.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("replay", help="replay captures: main's settings and variants")
    r.add_argument("captures", nargs="+", type=Path)
    r.add_argument("--set", dest="variants", action="append", default=[], metavar="K=V[,K=V]",
                   help="one variant: comma-separated MPCConfig fields (repeatable)")
    args = ap.parse_args(argv)
    from dartmpc.errors import DartError

    try:
        if args.cmd == "capture":
            print(json.dumps(capture(args.scenario, args.seed, args.vehicle, args.out)))
            return 0
        variants = {"main": {}}
        for v in args.variants:
            try:
                variants[v] = dict(_setting(p) for p in v.split(","))
            except argparse.ArgumentTypeError as e:
                ap.error(str(e))
        for path in args.captures:
            if not path.is_file():
                ap.error(f"no capture file {path}")
            calls = pickle.loads(path.read_bytes())
            if not calls:
                print(json.dumps({"capture": str(path), "calls": 0}))
                continue
            runs = {name: replay(calls, over) for name, over in variants.items()}
            print(json.dumps({"capture": str(path), "calls": len(calls),
                              "variants": [_summary(n, r_, runs["main"])
                                           for n, r_ in runs.items()]}))
    except (DartError, TypeError, pickle.UnpicklingError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
