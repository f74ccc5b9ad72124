"""Metric definitions (DESIGN.md) on constructed cases."""

from __future__ import annotations

import numpy as np
import pytest

from dartmpc.sim.metrics import (
    boundary_excursion,
    boundary_summary,
    collision_summary,
    count_events,
    delay_bound_summary,
    ego_corners,
    percentile_summary_ms,
)
from dartmpc.track import Track


@pytest.fixture(scope="module")
def straight():
    x = np.linspace(0.0, 200.0, 101)
    xy = np.stack([x, np.zeros_like(x)], axis=1)
    return Track.from_centerline("straight", xy, np.full(101, 5.0), np.full(101, 5.0),
                                 closed=False)


def _signal(episodes, dt=0.01, t_end=5.0):
    t = np.arange(0.0, t_end, dt)
    flag = np.zeros(t.size, dtype=bool)
    for a, b in episodes:
        flag[(t >= a - 1e-9) & (t < b - 1e-9)] = True
    return t, flag


def test_events_separated_by_less_than_half_a_second_count_once():
    t, f = _signal([(1.0, 1.5), (1.9, 2.3)])  # 0.4 s fully inside between them
    assert count_events(t, f) == 1


def test_events_separated_by_more_than_half_a_second_count_twice():
    t, f = _signal([(1.0, 1.5), (2.1, 2.3)])  # 0.6 s fully inside
    assert count_events(t, f) == 2


def test_no_event_and_single_sample_event():
    t = np.arange(0, 1, 0.01)
    assert count_events(t, np.zeros_like(t, dtype=bool)) == 0
    f = np.zeros_like(t, dtype=bool)
    f[50] = True
    assert count_events(t, f) == 1


def test_a_corner_just_outside_counts(straight):
    width = 2.0
    y_in, y_out = 3.99, 4.01  # left corner at 4.99 (inside) / 5.01 (outside)
    c = ego_corners(np.array([50.0, 50.0]), np.array([y_in, y_out]), np.zeros(2), 4.0, width)
    depth = boundary_excursion(straight, c)
    assert depth[0] < 0.0
    assert depth[1] == pytest.approx(0.01, abs=1e-6)
    t = np.array([0.0, 0.01])
    summary = boundary_summary(t, depth)
    assert summary["boundary_violations"] == 1
    assert summary["max_violation_m"] == pytest.approx(0.01, abs=1e-6)


def test_a_rotated_corner_on_the_right_counts(straight):
    # yawed car near the right edge: only its rear-right corner crosses y = -5
    psi = 0.2
    c = ego_corners(np.array([80.0]), np.array([-3.65]), np.array([psi]), 4.0, 2.0)
    depth = boundary_excursion(straight, c)
    lowest = (c[0, :, 1]).min()
    assert depth[0] == pytest.approx(-5.0 - lowest, abs=1e-6)
    assert depth[0] > 0.0


def test_collision_events_and_min_gap():
    t = np.arange(0.0, 3.0, 0.01)
    g = np.full((t.size, 2), 5.0)
    g[(t > 1.0) & (t < 1.2), 0] = 0.0
    g[(t > 1.5) & (t < 1.6), 0] = 0.0  # < 0.5 s later: same event
    g[(t > 2.5) & (t < 2.6), 1] = 0.0  # other opponent: its own event
    g[10, 1] = 0.7
    out = collision_summary(t, g)
    assert out == {"collisions": 2, "min_gap_m": 0.0}
    assert collision_summary(t, np.empty((t.size, 0))) == {"collisions": 0, "min_gap_m": None}


def test_delay_bound_and_timing_summaries():
    db = delay_bound_summary([0.01, 0.02, 0.05], [0.03, 0.03, 0.03])
    assert db["coverage"] == pytest.approx(2 / 3)
    assert db["mean_margin_ms"] == pytest.approx((20 + 10 - 20) / 3)
    ms = percentile_summary_ms([0.001] * 99 + [0.1])
    assert ms["median"] == pytest.approx(1.0)
    assert ms["max"] == pytest.approx(100.0)
