"""Benchmark: our sparse sequential-QP minimum-curvature line vs TUM's ``opt_min_curv`` on Monza.

Same input for both: the Monza centre line of /work/shared/data (../shared/data), smoothed and
resampled every 3 m by :func:`smooth_closed_centerline`, widths reduced by the offset of the
smoothed points, optimisation width 1.5 m. TUM's inputs are prepared as in their pipeline:
``tph.calc_splines`` on the closed reference (spline system matrix A and normals), then
``tph.opt_min_curv(reftrack, normvectors, A, kappa_bound, w_veh)`` (one linearisation, dense
quadprog). Both curvature costs (integral kappa^2 ds) are evaluated by the same
:func:`curvature_cost`. Prints ONE JSON line. Usage: ``python benchmarks/bench_raceline.py``.
"""

from __future__ import annotations

import json
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from dartmpc.planning.raceline import (
    curvature_cost,
    min_curvature_offsets,
    smooth_closed_centerline,
)
from dartmpc.track import load_track

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "racetrack-database" / "tracks"
W_OPT = 1.5       # w_veh + 2 margin, m
DS = 3.0          # TUM's default reference step, m
KAPPA_BOUND = 0.2  # 1/m, TUM's curvature bound (inactive for Monza)
REPEATS = 5


def _input() -> tuple[np.ndarray, np.ndarray]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        track = load_track(DATA / "Monza.csv")
    p, n = smooth_closed_centerline(track.position(np.arange(0.0, track.length, 1.0)), DS)
    s_c, e = track.to_frenet(p)
    reftrack = np.column_stack([p, track.width_right(s_c) + e, track.width_left(s_c) - e])
    return reftrack, n


def ours(reftrack: np.ndarray, normals: np.ndarray) -> np.ndarray:
    half = 0.5 * W_OPT
    res = min_curvature_offsets(reftrack[:, :2], normals, -reftrack[:, 2] + half,
                                reftrack[:, 3] - half)
    return reftrack[:, :2] + res.alpha[:, None] * normals


def tum(reftrack: np.ndarray) -> np.ndarray:
    import trajectory_planning_helpers as tph

    closed = np.vstack([reftrack[:, :2], reftrack[:1, :2]])
    _, _, A, normvec = tph.calc_splines.calc_splines(path=closed)
    alpha, _ = tph.opt_min_curv.opt_min_curv(reftrack, normvec, A, KAPPA_BOUND, W_OPT)
    return reftrack[:, :2] + alpha[:, None] * normvec


def main() -> None:
    reftrack, normals = _input()
    t_ours, line = [], None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        line = ours(reftrack, normals)
        t_ours.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    line_tum = tum(reftrack)   # one run: it takes over a minute
    t_tum = time.perf_counter() - t0
    med = statistics.median(t_ours)
    print(json.dumps({
        "bench": "raceline_monza", "points": len(reftrack), "w_opt_m": W_OPT,
        "ours_median_s": round(med, 4), "ours_p99_s": round(float(np.percentile(t_ours, 99)), 4),
        "tum_opt_min_curv_s": round(t_tum, 3), "speedup": round(t_tum / med, 1),
        "cost_ours": round(curvature_cost(line), 5), "cost_tum": round(curvature_cost(line_tum), 5),
        "cost_ratio": round(curvature_cost(line) / curvature_cost(line_tum), 4),
    }))


if __name__ == "__main__":
    main()
