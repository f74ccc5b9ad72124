"""Benchmark: vectorised Cartesian -> Frenet on a track (10k points inside the track).

Times ``Track.to_frenet`` (wall clock and process CPU time) against two baselines run in the same process on the same points:
the nearest sample of a 5 cm dense polyline (k-d tree, no refinement) and TUM's
``trajectory_planning_helpers.path_matching_global`` (per point, on a 1 m polyline).
Prints ONE JSON line: medians / p99s (ms), per-point cost, accuracy and ratios.

Usage: python benchmarks/bench_frenet.py [TRACK] [--points N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
from scipy.spatial import cKDTree

from dartmpc.track import load_track


def _timed(fn, repeats: int, clock=time.perf_counter) -> tuple[np.ndarray, object]:
    """Run ``fn`` ``repeats`` times; return the times (ms) by ``clock`` and the last result."""
    out, times = None, []
    for _ in range(repeats):
        t0 = clock()
        out = fn()
        times.append(clock() - t0)
    return np.array(times) * 1e3, out


def per_pt(times_ms: np.ndarray, n: int) -> float:
    """Median cost per point (µs)."""
    return float(np.median(times_ms)) * 1e3 / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("track", nargs="?", default="dart-gp")
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--tph-points", type=int, default=300)
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = load_track(args.track)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, tr.length, args.points)
    u = rng.uniform(-0.95, 0.95, args.points)
    e = np.where(u > 0, u * tr.width_left(s), u * tr.width_right(s))
    xy = tr.to_cartesian(s, e)

    t_ours, (s1, e1) = _timed(lambda: tr.to_frenet(xy), args.repeats)
    err_ours = float(np.abs(tr.to_cartesian(s1, e1) - xy).max())
    # CPU time of this process: less sensitive than wall time to other jobs on shared cores
    t_cpu, _ = _timed(lambda: tr.to_frenet(xy), args.repeats, time.process_time)

    s_dense = np.arange(0.0, tr.length, 0.05)
    tree = cKDTree(tr.position(s_dense))
    t_dense, (_, idx) = _timed(lambda: tree.query(xy), args.repeats)
    s_d = s_dense[idx]
    ds = np.abs((s_d - s + tr.length / 2) % tr.length - tr.length / 2)
    err_dense = float(ds.max())

    import trajectory_planning_helpers as tph

    s_cl = np.arange(0.0, tr.length, 1.0)
    path = np.c_[s_cl, tr.position(s_cl)]
    path = np.vstack([path, [tr.length, *tr.position(0.0)]])
    sub = xy[: args.tph_points]

    def tph_all():
        return np.array([tph.path_matching_global.path_matching_global(path, p)[0] for p in sub])

    t_tph, s_tph = _timed(tph_all, 3)
    ds_tph = np.abs((s_tph - s[: len(sub)] + tr.length / 2) % tr.length - tr.length / 2)
    print(json.dumps({
        "benchmark": "frenet", "track": tr.name, "points": args.points, "repeats": args.repeats,
        "ours_median_ms": round(float(np.median(t_ours)), 3),
        "ours_p99_ms": round(float(np.percentile(t_ours, 99)), 3),
        "ours_cpu_median_ms": round(float(np.median(t_cpu)), 3),
        "ours_us_per_point": round(per_pt(t_ours, args.points), 4),
        "ours_max_roundtrip_err_m": err_ours,
        "dense5cm_kdtree_median_ms": round(float(np.median(t_dense)), 3),
        "dense5cm_kdtree_p99_ms": round(float(np.percentile(t_dense, 99)), 3),
        "dense5cm_max_s_err_m": round(err_dense, 4),
        "tph_us_per_point": round(per_pt(t_tph, len(sub)), 2),
        "tph_max_s_err_m": round(float(ds_tph.max()), 4),
        "ratio_ours_vs_dense5cm": round(float(np.median(t_ours) / np.median(t_dense)), 3),
        "ratio_tph_vs_ours_per_point": round(per_pt(t_tph, len(sub))
                                             / per_pt(t_ours, args.points), 1),
    }))


if __name__ == "__main__":
    main()
