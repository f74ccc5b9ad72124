"""Planner + convex region on a real TUM circuit (Track as the Road) and the region figure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dartmpc.planning.frenet import FrenetPlanner, FrenetState
from dartmpc.planning.region import Box, LaneBounds, convex_region


@dataclass(frozen=True)
class Opp:  # same fields as dartmpc.control.base.OpponentObs
    s: float
    e: float
    vs: float = 0.0
    ve: float = 0.0
    length: float = 4.6
    width: float = 2.0


def test_planner_and_region_on_a_real_circuit_across_the_start_line(shared_data):
    from dartmpc.track import load_track

    track = load_track(shared_data / "racetrack-database" / "tracks" / "Monza.csv")
    L = track.length
    planner = FrenetPlanner(track, 20.0, track_length=L)
    s0 = L - 30.0
    opp = Opp(s=(s0 + 45.0) % L, e=0.0, vs=5.0)  # ahead, across s = 0
    plan = planner.plan(FrenetState(s=s0, s_d=20.0), [opp])
    assert not plan.no_free_candidate
    # inside the real (varying) track widths along the whole plan
    wl, wr = track.width_left(plan.s % L), track.width_right(plan.s % L)
    assert np.all(plan.d + 1.0 <= wl) and np.all(plan.d - 1.0 >= -wr)
    lane = LaneBounds.from_road(track, s0, 10.0, 50.0, track_length=L)
    box = Box.around(opp.s, opp.e, opp.length, opp.width)
    for backend in ("halfplane", "iris"):
        reg = convex_region([s0, 0.0], [box], lane, backend=backend, inflate=(2.6, 1.2),
                            window=(10.0, 50.0), path_se=plan.se, track_length=L)
        assert reg.contains(reg.seed)
        assert not reg.contains([s0 + 45.0, 0.0])  # the obstacle, unwrapped next to the ego
        assert reg.area > 20.0


def test_region_figure_is_written(tmp_path):
    from dartmpc.viz.region_plots import plot_region

    lane = LaneBounds.uniform(-20.0, 80.0, 5.0, -5.0)
    boxes = [Box.around(30.0, 1.5, 4.6, 2.0)]
    reg = convex_region([0.0, 0.0], boxes, lane, backend="halfplane", inflate=(2.6, 1.2))
    out = plot_region(tmp_path / "fig" / "region.png", reg, boxes, lane, inflate=(2.6, 1.2),
                      planned_se=np.column_stack([np.arange(40.0), np.zeros(40)]),
                      ego_se=[0.0, 0.0])
    assert out.exists() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000
