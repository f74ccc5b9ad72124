"""Run metrics as docs/architecture.md ("Metric definitions") defines them: the CLI-contract
keys of ``dartmpc run``.

All metrics are evaluated on the low-level ticks (the rows of ``trajectory.csv``, 100 Hz by
default) from the true plant pose; the ego footprint is the vehicle's length x width box
centred on its CoG and aligned with its heading psi.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dartmpc.sim.geometry import box_corners_array

EVENT_SEPARATION_S = 0.5
"""Two outside (or overlap) episodes are distinct events when separated by >= this time (s)."""


def count_events(t: np.ndarray, flag: np.ndarray, min_separation: float = EVENT_SEPARATION_S) -> int:
    """Number of distinct events in a sampled boolean signal.

    ``flag[i]`` says whether sample ``i`` (at time ``t[i]``, s) is "in the event" (outside the
    track, overlapping an opponent). A new event starts at a flagged sample when no earlier
    sample was flagged, or when the time since the last flagged sample is >= ``min_separation``
    (i.e. the vehicle was fully inside for at least that long, to sample resolution).
    """
    t = np.asarray(t, dtype=float)
    idx = np.flatnonzero(np.asarray(flag, dtype=bool))
    if idx.size == 0:
        return 0
    gaps = np.diff(t[idx])
    return 1 + int(np.count_nonzero(gaps >= min_separation - 1e-9))


def corner_excursions(track, corners: np.ndarray) -> np.ndarray:
    """Excursion of each footprint corner beyond the track boundary (n, 4), m (<= 0 inside).

    ``corners`` (n, 4, 2) world-frame footprint corners; each corner is located in the track's
    Frenet frame and compared with ``width_left`` / ``width_right`` at its own ``s``.
    """
    n = corners.shape[0]
    s, e = track.to_frenet(corners.reshape(-1, 2))
    s, e = np.asarray(s, dtype=float), np.asarray(e, dtype=float)
    wl = np.asarray(track.width_left(s), dtype=float)
    wr = np.asarray(track.width_right(s), dtype=float)
    return np.maximum(e - wl, -wr - e).reshape(n, 4)


def boundary_excursion(track, corners: np.ndarray) -> np.ndarray:
    """Deepest excursion beyond the track boundary per pose (m; <= 0 means fully inside)."""
    return corner_excursions(track, corners).max(axis=1)


def ego_corners(x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: float, width: float):
    """(n, 4, 2) corners of the ego footprint at the true poses."""
    return box_corners_array(x, y, psi, length, width)


def percentile_summary_ms(samples_s: Sequence[float]) -> dict[str, float | None]:
    """``{median, p99, max}`` of wall-clock samples given in seconds, reported in ms."""
    return count_summary(np.asarray(samples_s, dtype=float) * 1e3)


def stage_summary(infos: Sequence[Mapping], key: str = "stages_ms"
                  ) -> dict[str, dict[str, float]]:
    """Per stage of the controllers' ``info[key]`` (``stages_ms``: wall clock,
    ``stages_cpu_ms``: thread CPU time): ``{median, p99, share}`` (ms; share = the stage's sum
    over the sum of all stages' times), in the order the stages first ran. Cycles without a
    stage count it as 0 ms (e.g. ``region`` in cycles without opponents)."""
    stages: dict[str, list[float]] = {}
    rows = [info.get(key) or {} for info in infos]
    for row in rows:
        for name in row:
            stages.setdefault(name, [])
    if not stages:
        return {}
    table = np.array([[float(row.get(name, 0.0)) for name in stages] for row in rows])
    total = float(table.sum()) or 1.0
    return {name: {"median": float(np.median(table[:, j])),
                   "p99": float(np.percentile(table[:, j], 99)),
                   "share": float(table[:, j].sum()) / total}
            for j, name in enumerate(stages)}


def count_summary(values: Sequence[float]) -> dict[str, float | None]:
    """``{median, p99, max}`` of per-cycle counts (e.g. solver iterations)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def delay_bound_summary(t_c: Sequence[float], bound: Sequence[float]) -> dict[str, float | None]:
    """``coverage`` = fraction of cycles with t_c <= bound; ``mean_margin_ms`` = mean(bound - t_c)."""
    tc, b = np.asarray(t_c, dtype=float), np.asarray(bound, dtype=float)
    if tc.size == 0:
        return {"coverage": None, "mean_margin_ms": None}
    return {
        "coverage": float(np.mean(tc <= b)),
        "mean_margin_ms": float(np.mean(b - tc) * 1e3),
    }


def tracking_summary(t: np.ndarray, e1: np.ndarray, speed: np.ndarray) -> dict[str, float | None]:
    """rms / max |e1| (m, w.r.t. the controller reference) and the time-mean speed (m/s)."""
    if len(t) == 0:
        return {"rms_e1_m": None, "max_abs_e1_m": None, "mean_speed_mps": None}
    return {
        "rms_e1_m": float(np.sqrt(np.mean(np.square(e1)))),
        "max_abs_e1_m": float(np.max(np.abs(e1))),
        "mean_speed_mps": float(np.mean(speed)),
    }


def boundary_summary(t: np.ndarray, depth: np.ndarray) -> dict[str, float | int]:
    """``boundary_violations`` (distinct events) and ``max_violation_m`` (0 when none)."""
    outside = depth > 0.0
    return {
        "boundary_violations": count_events(t, outside),
        "max_violation_m": float(max(0.0, depth.max())) if len(depth) else 0.0,
    }


def collision_summary(t: np.ndarray, gaps: np.ndarray) -> dict[str, float | int | None]:
    """``collisions`` and ``min_gap_m`` from per-opponent gaps ``gaps`` (n, n_opp), m.

    Events are counted per opponent (0 gap = footprint overlap) and summed; ``min_gap_m`` is
    null without opponents.
    """
    if gaps.size == 0:
        return {"collisions": 0, "min_gap_m": None}
    n_events = sum(count_events(t, gaps[:, j] <= 0.0) for j in range(gaps.shape[1]))
    return {"collisions": int(n_events), "min_gap_m": float(gaps.min())}
