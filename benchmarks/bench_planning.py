"""Per-cycle cost of the planning layer: prediction, Frenet planner, convex region (both backends).

Scenario: the default built-in circuit (a ``UniformLane`` if the track module is unavailable),
ego at 25 m/s along the reference, 1 or 3 slower opponents ahead at seeded random offsets; the
ego follows its own plan 0.1 s per cycle; an opponent that falls 10 m behind reappears
50-70 m ahead, so every cycle has opponents in or near the region's window. Each cycle runs
the stages in ``stages()`` order and times each one; the MPC joins as one more stage when
integrated (``extra`` of ``run``: name -> callable(ctx), ctx holds state, opps, prediction,
plan and the regions).

Prints ONE JSON line: per opponent count the median and p99 (ms) of every stage, the cycle
total (predict + plan + region with the default backend), the ratio of the IRIS backend's
median to the built-in half-plane baseline (same process, same inputs), the region sizes and
the backends' agreement (intersection over union of the two polygons).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dartmpc.planning.frenet import FrenetPlanner, FrenetPlannerParams, FrenetState, UniformLane
from dartmpc.planning.prediction import predict_constant_velocity, signed_gap
from dartmpc.planning.region import (
    LaneBounds,
    convex_region,
    opponent_boxes,
    polygon_area,
    polygon_vertices,
)

CYCLES, WARMUP = 200, 10
V_EGO = 25.0
WINDOW = (10.0, 50.0)


@dataclass(frozen=True)
class Opp:  # the fields of dartmpc.control.base.OpponentObs
    s: float
    e: float
    vs: float
    ve: float
    length: float = 4.6
    width: float = 2.0


def _road():
    try:
        from dartmpc.track import DEFAULT_TRACK, load_track

        track = load_track(DEFAULT_TRACK)
        return track, track.length, track.name
    except Exception:  # noqa: BLE001 - the benchmark still measures the planning layer
        return UniformLane(5.0, 5.0), None, "uniform-lane"


def stages(planner: FrenetPlanner, road, L, params: FrenetPlannerParams):
    """The timed stages of one cycle, in order; each maps the cycle context to its result."""
    inflate = (0.5 * params.ego_length + 0.3, 0.5 * params.ego_width + 0.2)

    def region(backend: str) -> Callable[[dict], object]:
        def run(ctx: dict) -> object:
            st = ctx["state"]
            lane = LaneBounds.from_road(road, st.s, *WINDOW, ds=2.0, track_length=L)
            boxes = opponent_boxes(ctx["prediction"], slice(0, 1))
            return convex_region([st.s, st.d], boxes, lane, backend=backend, inflate=inflate,
                                 window=WINDOW, path_se=ctx["plan"].se, track_length=L)
        return run

    return {
        "predict": lambda ctx: predict_constant_velocity(ctx["opps"], planner.t, track_length=L),
        "planner": lambda ctx: planner.plan(ctx["state"], prediction=ctx["prediction"]),
        "region_iris": region("iris"),
        "region_halfplane": region("halfplane"),
    }


def run(n_opp: int, seed: int, extra: dict[str, Callable[[dict], object]] | None = None) -> dict:
    road, L, _ = _road()
    params = FrenetPlannerParams()
    planner = FrenetPlanner(road, V_EGO, params, track_length=L)
    steps = {**stages(planner, road, L, params), **(extra or {})}
    key = {"predict": "prediction", "planner": "plan"}
    rng = np.random.default_rng(seed)
    s0 = 100.0
    opps = [Opp(s0 + rng.uniform(25, 70), rng.uniform(-2.5, 2.5), rng.uniform(10, 18),
                rng.uniform(-0.2, 0.2)) for _ in range(n_opp)]
    state = FrenetState(s=s0, s_d=V_EGO)
    times = {k: [] for k in steps}
    areas, ious, no_free = {"iris": [], "halfplane": []}, [], 0
    for cycle in range(CYCLES + WARMUP):
        ctx: dict = {"state": state, "opps": opps}
        for name, fn in steps.items():
            t0 = time.perf_counter()
            out = fn(ctx)
            if cycle >= WARMUP:
                times[name].append((time.perf_counter() - t0) * 1e3)
            ctx[key.get(name, name)] = out
        plan = ctx["plan"]
        no_free += int(plan.no_free_candidate and cycle >= WARMUP)
        ri, rh = ctx["region_iris"], ctx["region_halfplane"]
        if cycle >= WARMUP:
            areas["iris"].append(ri.area)
            areas["halfplane"].append(rh.area)
            inter = polygon_vertices(np.vstack([ri.A, rh.A]), np.r_[ri.b, rh.b], ri.seed)
            ia = polygon_area(inter)
            ious.append(ia / max(ri.area + rh.area - ia, 1e-12))
        # follow the plan for one step; opponents move at constant velocity
        state = FrenetState(plan.s[1], plan.s_d[1], plan.s_dd[1], plan.d[1], plan.d_d[1],
                            plan.d_dd[1])
        if L is not None:
            state = FrenetState(state.s % L, *(getattr(state, f) for f in
                                               ("s_d", "s_dd", "d", "d_d", "d_dd")))
        opps = [Opp(o.s + o.vs * params.dt, o.e + o.ve * params.dt, o.vs, o.ve) for o in opps]
        # an opponent left more than 10 m behind reappears 50-70 m ahead (obstacles every cycle)
        opps = [o if signed_gap(o.s, state.s, L) > -10.0 else
                Opp(state.s + rng.uniform(50, 70), rng.uniform(-2.5, 2.5), o.vs, o.ve)
                for o in opps]
    stats = {k: {"median": round(float(np.median(v)), 3),
                 "p99": round(float(np.percentile(v, 99)), 3)} for k, v in times.items()}
    cycle_ms = np.sum([times[k] for k in ("predict", "planner", "region_iris")], axis=0)
    stats["cycle"] = {"median": round(float(np.median(cycle_ms)), 3),
                      "p99": round(float(np.percentile(cycle_ms, 99)), 3)}
    return {
        "ms": stats,
        "ratio_iris_vs_halfplane": round(stats["region_iris"]["median"]
                                         / stats["region_halfplane"]["median"], 2),
        "n_candidates": plan.n_candidates,
        "no_free_candidate_cycles": no_free,
        "region_area_m2": {k: {"median": round(float(np.median(v)), 1),
                               "min": round(float(np.min(v)), 1)} for k, v in areas.items()},
        "region_iou": {"median": round(float(np.median(ious)), 3),
                       "min": round(float(np.min(ious)), 3)},
    }


def closed_loop(n_opp: int) -> dict:
    """Planner + region + MPC per cycle: Plan A's whole ``plan()`` in the overtake-turn scenario.

    ``mpc_ms`` of a run is the wall-clock of every high-level cycle (obstacle layer: prediction,
    Frenet planner, IRIS/half-plane region, CBF rows; then linearisation, QP update and solve).
    Computation delay const:0 isolates the controller's own cost; with 3 opponents two more
    slower cars are placed further along the corner.
    """
    from dataclasses import replace

    from dartmpc.sim.opponents import OpponentSpec
    from dartmpc.sim.run import run_scenario
    from dartmpc.sim.scenario import load_scenario

    sc = load_scenario("overtake-turn")
    extra = (OpponentSpec("car-2", s=1530.0, e=3.0, v=15.0),
             OpponentSpec("car-3", s=1600.0, e=-3.0, v=14.0))
    sc = replace(sc, opponents=tuple(sc.opponents) + extra[: n_opp - 1], compute_delay="const:0")
    res = run_scenario(sc, {}, progress=False)
    return {"plan_a_cycle_ms": {k: round(float(res["mpc_ms"][k]), 3) for k in ("median", "p99")},
            "cycles": res["counters"]["cycles"], "collisions": res["collisions"]}


def main() -> None:
    _, _, road_name = _road()
    out = {"bench": "planning", "road": road_name, "cycles": CYCLES, "v_ego_mps": V_EGO,
           "opponents": {str(n): run(n, seed=n) | {"closed_loop": closed_loop(n)}
                         for n in (1, 3)}}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
