"""Dump the closed-loop trajectories of a few reference runs, or compare two dumps.

A refactoring that keeps behaviour must keep these runs identical: the plant state, the issued
commands, the cycle times and bounds and every cycle's plan (byte-for-byte, or within
``--tol``). Runs: the ``lap`` scenario on ``--track`` (default dart-short), seed ``--seed``,
with Plan A (full), Plan B (full) and pure pursuit (or the ``--runs`` given), the paper's
delays; ``--vehicle``, ``--plant`` and ``--t-max`` (s) override the scenario's.

    python scripts/trajectory_fingerprint.py dump out/before.npz
    python scripts/trajectory_fingerprint.py dump out/after.npz
    python scripts/trajectory_fingerprint.py compare out/before.npz out/after.npz
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

RUNS = (("plan-a", "full"), ("plan-b", "full"), ("pure-pursuit", "full"))


def _arrays(controller: str, compensation: str, track: str, seed: int,
            extra: dict[str, object]) -> dict[str, np.ndarray]:
    from dartmpc.sim.run import prepare, simulate_prepared
    from dartmpc.sim.scenario import load_scenario

    sc = load_scenario("lap").with_overrides({"track": track, "controller": controller,
                                             "compensation": compensation, "seed": seed,
                                             **extra})
    env = prepare(sc)
    kwargs = {"track": env.track, "reference": env.reference, "x0": env.x0,
              "config": env.config, "rng": env.rng, "opponents": env.opponents}
    slog = simulate_prepared(sc, env, kwargs, progress=False)
    plans = [p[2] for p in slog.plans]
    n = max((p.shape[0] for p in plans if p is not None), default=0)
    plan = np.full((len(plans), n, 7), np.nan)
    for i, p in enumerate(plans):
        if p is not None:
            plan[i, :p.shape[0]] = p
    status = np.array([str(i.get("status", "")) for i in slog.infos])
    return {"t": slog.t, "state": slog.state, "u_cmd": slog.u_cmd, "cycle_t": slog.cycle_t,
            "cycle_tc": slog.cycle_tc, "cycle_bound": slog.cycle_bound, "plan": plan,
            "plan_t": np.array([p[0] for p in slog.plans]), "status": status,
            "lap_times": np.array(slog.lap_times)}


def dump(path: str, track: str, seed: int, runs: tuple[tuple[str, str], ...] = RUNS,
         extra: dict[str, object] | None = None) -> None:
    out = {}
    for ctrl, comp in runs:
        t0 = time.perf_counter()
        for k, v in _arrays(ctrl, comp, track, seed, extra or {}).items():
            out[f"{ctrl}/{comp}/{k}"] = v
        print(f"{ctrl}/{comp}: {out[f'{ctrl}/{comp}/t'].size} ticks, "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    np.savez_compressed(path, **out)


def compare(a: str, b: str, tol: float) -> int:
    da, db = np.load(a), np.load(b)
    bad = 0
    for k in sorted(set(da.files) | set(db.files)):
        if k not in da.files or k not in db.files:
            print(f"{k}: only in one dump")
            bad += 1
            continue
        x, y = da[k], db[k]
        if x.shape != y.shape:
            print(f"{k}: shape {x.shape} vs {y.shape}")
            bad += 1
        elif x.dtype.kind in "US":
            n = int(np.count_nonzero(x != y))
            if n:
                print(f"{k}: {n} entries differ")
                bad += 1
        else:
            same = np.array_equal(x, y, equal_nan=True)
            err = 0.0 if same else float(np.nanmax(np.abs(x - y)))
            if not same and not err <= tol:
                print(f"{k}: max |diff| {err:.3g}")
                bad += 1
            elif not same:
                print(f"{k}: within tolerance (max |diff| {err:.3g})")
    print("identical" if not bad else f"{bad} arrays differ")
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("path")
    d.add_argument("--track", default="dart-short")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--runs", default=",".join(f"{a}:{b}" for a, b in RUNS),
                   help="comma-separated CONTROLLER:COMPENSATION")
    d.add_argument("--vehicle")
    d.add_argument("--plant")
    d.add_argument("--t-max", type=float)
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--tol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.cmd == "dump":
        runs = tuple(tuple(r.split(":", 1)) for r in args.runs.split(","))
        extra = {k: v for k, v in (("vehicle", args.vehicle), ("plant", args.plant),
                                   ("t_max", args.t_max)) if v is not None}
        dump(args.path, args.track, args.seed, runs, extra)
        return 0
    return compare(args.a, args.b, args.tol)


if __name__ == "__main__":
    sys.exit(main())
