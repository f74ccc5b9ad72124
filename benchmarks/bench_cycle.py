"""Benchmark: the WHOLE high-level cycle, in the mode the controllers run in (paper's delays).

Every case is a closed-loop run of the simulator (``dartmpc run`` without output files) with
full compensation, the paper's computation delay (``paper``) and t_a = 30 ms. A cycle is the
controller's ``plan(obs)`` from the observation to the emitted plan — measurement (controller
state), delay shift (the prediction over t̂_c + t_a), the planner and convex region with
opponents, linearisation, bounds, the QP and the plan's bookkeeping — as the controller times
it (``info["plan_ms"]``, its stages in ``info["stages_ms"]``), and in the thread's CPU time
(``time.thread_time``: the controller's own work, without the time the thread waited for a
core — on a machine shared by many processes the wall clock is mostly that wait).

Cases: Plan A on a lap of ``dart-short`` (and ``a-lap-nodelay``: the same without delays or
compensation, what ``bench_mpc.py`` measures, to see what the delayed mode adds); Plan A in ``static-obstacle``, ``sudden-braking``,
``overtake-turn`` (one opponent each) and ``benchmarks/scenarios/overtake-three.yaml``
(three); Plan B on a lap of ``dart-short`` and in ``overtake-turn``. Per case: median, p99 and
max of the cycle (ms, wall and CPU), OSQP iterations (median / p99 / max), each stage's CPU
median / p99 (ms) and share of the cycle, capped / fallback cycles and whether the run stayed
clean.

Jitter baseline: after every cycle the same process times a fixed piece of work of the same
kind (a cold-started OSQP solve of one fixed Plan A QP plus a fixed linearisation: identical
work every time). Its spread is the machine's, not the controller's; ``*_over_baseline`` put
each case's median / p99 against the baseline's (the machine is shared; read ratios).

Construction: Plan A and Plan B built as ``dartmpc run`` builds them (identification of the
car, disturbance set / tube schedule, QPs), timed per part in a fresh process state, then once
more with the process's caches warm (what each further run of a campaign pays).

Against the paper's own implementation: its logged computation times of the same kind of run
(``../shared/data/reference-traces/``, or ``DARTMPC_SHARED_DATA``: Plan A racing lap and
overtaking with compensation, Plan B with compensation, the road experiment) — means of
wall-clock times clipped at 100 ms and quantised to the simulator's 20 ms tick — against the
mean wall-clock cycle of the matching case here (``speedup`` = theirs / ours).

Prints ONE JSON line. Run: ``.venv/bin/python benchmarks/bench_cycle.py [--cases a-lap,...]
[--repeat N] [--records PATH]`` (``--repeat``: every case N times, the runs' medians / p99 under
``repeats``; ``--records``: every cycle of each case's first run as a JSON line in PATH).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
PAPER = {"compensation": "full", "compute_delay": "paper", "actuation_delay": 0.03}
CASES: dict[str, tuple[str, dict[str, Any]]] = {
    "a-lap": ("lap", {"track": "dart-short", "controller": "plan-a"}),
    "a-lap-nodelay": ("lap", {"track": "dart-short", "controller": "plan-a",
                              "compensation": "none", "compute_delay": "const:0",
                              "actuation_delay": 0.0}),
    "a-static-obstacle": ("static-obstacle", {"controller": "plan-a"}),
    "a-sudden-braking": ("sudden-braking", {"controller": "plan-a"}),
    "a-overtake-turn": ("overtake-turn", {"controller": "plan-a"}),
    "a-overtake-three": (str(HERE / "scenarios" / "overtake-three.yaml"),
                         {"controller": "plan-a"}),
    "b-lap": ("lap", {"track": "dart-short", "controller": "plan-b"}),
    "b-overtake-turn": ("overtake-turn", {"controller": "plan-b"}),
}


class _Baseline:
    """A fixed cold-start QP solve + linearisation (identical work on every call)."""

    def __init__(self) -> None:
        from dartmpc.control.model.dynamics import ControllerParams, discretize_batch
        from dartmpc.control.qp.tube_mpc import MPCConfig, QPData, TubeMPC
        from dartmpc.vehicle.identify import identify_all
        from dartmpc.vehicle.params import RACE_CAR

        p = ControllerParams.from_identification(identify_all(RACE_CAR), saturating=True)
        cfg = MPCConfig()
        N = cfg.N
        X = np.zeros((N + 1, 7))
        X[:, 4] = 40.0
        X[:, 5] = 40.0 * cfg.dt * np.arange(N + 1)
        U = np.zeros((N, 2))
        kap = 0.01 * np.sin(np.arange(N) / 5.0)
        self._lin = lambda: discretize_batch(X[:N], U, kap, p, cfg.dt)
        A, B, c = self._lin()
        x_ref = X.copy()
        x_ref[:, 4] = 45.0
        self._data = QPData(
            x_init=X[0], A=A, B=B, c=c, x_ref=x_ref, u_lb=np.tile([-0.3, -1.0], (N, 1)),
            u_ub=np.tile([0.3, 1.0], (N, 1)), u_prev=np.zeros(2), du_max=np.array([0.03, 0.25]),
            steer_lag_max=np.full(N, 0.1), e1_left=np.full(N, 4.0), e1_right=np.full(N, 4.0),
            cbf_left=np.full(N, 4.0), cbf_right=np.full(N, 4.0),
            box_lb=np.tile([-0.8, 0.0], (N, 1)), box_ub=np.tile([0.8, 90.0], (N, 1)))
        self._X, self._U = X, U
        self._mpc = TubeMPC(cfg)

    def __call__(self) -> tuple[float, float]:
        """(wall, thread CPU) ms of the fixed work."""
        t0, c0 = time.perf_counter(), time.thread_time()
        self._lin()
        self._mpc.reset_warm_start()
        self._mpc.solve(self._data, self._X, self._U)
        return (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3


class _Recorder:
    """The controller, with the baseline timed after each of its cycles."""

    def __init__(self, inner: Any, baseline: _Baseline) -> None:
        self._inner, self._baseline = inner, baseline
        self.infos: list[dict] = []
        self.cpu_ms: list[float] = []
        self.base: list[tuple[float, float]] = []
        self.obs: list[tuple[float, int]] = []   # (t, opponents seen) of each cycle

    def plan(self, obs):
        c0 = time.thread_time()
        plan = self._inner.plan(obs)
        self.cpu_ms.append((time.thread_time() - c0) * 1e3)
        self.infos.append(dict(plan.info))
        self.obs.append((float(obs.t), len(obs.opponents)))
        self.base.append(self._baseline())
        return plan

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def _stats(a) -> dict[str, float]:
    a = np.asarray(a, dtype=float)
    return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3)}


def cycle_records(name: str, rec: _Recorder) -> list[dict[str, Any]]:
    """One record per cycle of a case: what makes a slow cycle slow (``--records``).

    ``t`` (s, simulated) and ``opponents`` (count) of the observation, the cycle's thread
    ``cpu_ms`` and wall ``ms``, OSQP ``iterations`` and ``qp_ms``, each stage's CPU ms, and
    the ladder's ``fallback`` kind (None: the solve's plan) and ``capped`` / ``soft_active``."""
    out = []
    for k, (info, cpu, (t, n_opp)) in enumerate(zip(rec.infos, rec.cpu_ms, rec.obs)):
        out.append({"case": name, "cycle": k, "t": round(t, 3), "opponents": n_opp,
                    "cpu_ms": round(cpu, 3), "ms": round(float(info.get("plan_ms", 0.0)), 3),
                    "iterations": info.get("iterations"),
                    "qp_ms": None if info.get("qp_ms") is None else round(float(info["qp_ms"]), 3),
                    "stages_cpu_ms": {k2: round(v, 3) for k2, v in
                                      info.get("stages_cpu_ms", {}).items()},
                    "fallback": info.get("fallback_kind") if info.get("fallback") else None,
                    "capped": bool(info.get("capped", False)),
                    "soft_active": info.get("soft_active")})
    return out


def run_case(name: str, baseline: _Baseline,
             records: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """One closed-loop run of case ``name`` (module docstring), its statistics; with
    ``records`` (a list) the run's per-cycle records (:func:`cycle_records`) appended."""
    from dartmpc.sim.results import derive, evaluate
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import simulate

    spec, over = CASES[name]
    sc = load_scenario(spec).with_overrides({**PAPER, **over})
    env = prepare(sc)
    rec = _Recorder(env.controller, baseline)
    w0, p0 = time.perf_counter(), time.process_time()
    slog = simulate(env.plant, rec, env.delay, track=env.track,
                    reference=env.reference, x0=env.x0, config=env.config,
                    rng=env.rng, opponents=env.opponents)
    wall, proc = time.perf_counter() - w0, time.process_time() - p0
    if records is not None:
        records.extend(cycle_records(name, rec))
    veh = env.vehicle
    res = evaluate(slog, derive(slog, env.track, env.reference, veh.length, veh.width,
                                env.opponents))
    cyc = np.array([i.get("plan_ms", 0.0) for i in rec.infos])
    cpu = np.array(rec.cpu_ms)
    base, base_cpu = np.array(rec.base).T
    stages = res["cycle_stages_cpu_ms"]
    return {
        "cycles": int(cyc.size), "cycle_ms": {**_stats(cyc), "mean": round(float(cyc.mean()), 3)},
        "cycle_cpu_ms": _stats(cpu),
        "baseline_ms": _stats(base), "baseline_cpu_ms": _stats(base_cpu),
        "median_over_baseline": round(float(np.median(cyc) / np.median(base)), 2),
        "p99_over_baseline": round(float(np.percentile(cyc, 99) / np.percentile(base, 99)), 2),
        "cpu_median_over_baseline": round(float(np.median(cpu) / np.median(base_cpu)), 2),
        "osqp_iterations": res["solver_iterations"],
        "qp_ms": {k: round(v, 3) for k, v in res["qp_ms"].items()},
        "stages_cpu": {k: {"median_ms": round(v["median"], 3), "p99_ms": round(v["p99"], 3),
                           "share": round(v["share"], 3)} for k, v in stages.items()},
        "capped_cycles": res["capped_cycles"], "fallback_cycles": res["fallback_cycles"],
        "completed": res["completed"], "boundary_violations": res["boundary_violations"],
        "collisions": res["collisions"], "sim_time_s": round(res["sim_time_s"], 2),
        "wall_s": round(wall, 2),
        # the whole simulated run (plant, low level, controller) per simulated second, in the
        # process's CPU time without the baseline's: what the wall clock is on an idle core
        "cpu_s": round(proc - float(base_cpu.sum()) / 1e3, 2),
        "sim_over_cpu": round(res["sim_time_s"] / max(proc - float(base_cpu.sum()) / 1e3, 1e-9),
                              2),
    }


#: case -> (reference-trace file, column of the measured computation time)
REFERENCE = {"a-lap": ("racingA_lap_with_comp.csv", 1),
             "a-overtake-turn": ("racingA_overtaking_with_comp.csv", 1),
             "b-lap": ("racingB_standalone_with_comp.csv", 1),
             "a-static-obstacle": ("roadA_computation_times.csv", 1)}


def _shared_data() -> Path:
    import os

    env = os.environ.get("DARTMPC_SHARED_DATA")
    return Path(env) if env else HERE.parent.parent / "shared" / "data"


def reference_speedup(case: str, ours_mean_ms: float) -> dict[str, Any] | None:
    """The paper implementation's mean computation time for ``case`` and ours against it."""
    if case not in REFERENCE:
        return None
    name, col = REFERENCE[case]
    path = _shared_data() / "reference-traces" / name
    if not path.is_file():
        return None
    text = path.read_text().replace(",", " ")
    theirs = float(np.mean(np.loadtxt(text.splitlines(), ndmin=2)[:, col])) * 1e3
    return {"trace": name, "their_mean_ms": round(theirs, 1),
            "our_mean_ms": round(ours_mean_ms, 3), "speedup": round(theirs / ours_mean_ms, 1)}


def construction() -> dict[str, Any]:
    """Seconds to build Plan A / Plan B as ``dartmpc run`` does, per part: the car's
    identification (``identify_s``), the disturbance set W on the plant (``disturbance_s``)
    and the tube schedule from it (``tube_s``) — the calibration — and the controllers
    themselves, cold (first in the process: everything) and warm (identification, W and tube
    cached in the process). From a cached calibration (identification and W loaded) a build
    costs ``*_warm_s + tube_s`` (``plan-a_from_calibration_s``)."""
    from dartmpc.calibration import calibrate_on_plant
    from dartmpc.calibration.disturbance import identify_disturbance
    from dartmpc.control.registry import make_controller
    from dartmpc.control.tube.robust import TubeSchedule
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track import load_track
    from dartmpc.vehicle import get_vehicle

    veh = get_vehicle("race-car")
    line = compute_racing_line(load_track("dart-short"), vehicle=veh)
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    idn = calibrate_on_plant(veh, all_models=False)   # identification now, W on demand
    out["identify_s"] = time.perf_counter() - t0
    built = {}
    for ctrl in ("plan-a", "plan-b"):
        for when in ("cold", "warm"):
            t0 = time.perf_counter()
            built[ctrl] = make_controller(
                ctrl, reference=line.as_reference(), racing_line=line, vehicle=veh,
                identified=idn, compensation="full", compute_delay="paper",
                actuation_delay=0.03)
            out[f"{ctrl}_{when}_s"] = time.perf_counter() - t0
    model, dt = built["plan-a"].solver.model, built["plan-a"].solver.dt
    t0 = time.perf_counter()
    fit = identify_disturbance(veh, model, dt, np.random.default_rng(0))
    out["disturbance_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    TubeSchedule.build(model, dt, fit.W_bins)
    out["tube_s"] = time.perf_counter() - t0
    out["plan-a_from_calibration_s"] = out["plan-a_warm_s"] + out["tube_s"]
    return {k: round(v, 3) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=",".join(CASES),
                    help=f"comma-separated subset of {', '.join(CASES)}")
    ap.add_argument("--no-construction", action="store_true")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each case this many times (the first run's stats are reported, "
                         "every run's medians and p99 under 'repeats')")
    ap.add_argument("--records", metavar="PATH",
                    help="write every cycle of the cases' first runs to PATH, one JSON line "
                         "each (t, opponents, CPU ms, iterations, stages, fallback)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {args.repeat}")
    from dartmpc.control.model.dynamics import linearisation_backend

    out: dict[str, Any] = {"bench": "cycle", "linearisation": linearisation_backend()}
    if not args.no_construction:
        out["construction"] = construction()
    baseline = _Baseline()
    for _ in range(20):
        baseline()   # warm-up (first solves, caches)
    records: list[dict[str, Any]] | None = [] if args.records else None
    for name in (c.strip() for c in args.cases.split(",")):
        runs = [run_case(name, baseline, records)]
        runs += [run_case(name, baseline) for _ in range(args.repeat - 1)]
        out[name] = runs[0]
        if args.repeat > 1:   # the same run again: what the machine's noise does to the stats
            out[name]["repeats"] = {
                "cycle_cpu_median_ms": [r["cycle_cpu_ms"]["median"] for r in runs],
                "cycle_cpu_p99_ms": [r["cycle_cpu_ms"]["p99"] for r in runs],
                "cpu_median_over_baseline": [r["cpu_median_over_baseline"] for r in runs],
                "cycle_median_ms": [r["cycle_ms"]["median"] for r in runs]}
        ref = reference_speedup(name, out[name]["cycle_ms"]["mean"])
        if ref is not None:
            out[name]["paper_implementation"] = ref
    if records is not None:
        Path(args.records).write_text("".join(json.dumps(r) + "\n" for r in records))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
