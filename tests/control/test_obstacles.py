"""ObstacleLayer (dartmpc.control.traffic.obstacles): the convex region of a static scene."""

from __future__ import annotations

import numpy as np
import pytest

from dartmpc.control.base import OpponentObs
from dartmpc.control.traffic.obstacles import ObstacleConfig, ObstacleLayer
from dartmpc.track import load_track

N, DT, M = 30, 0.05, 8


@pytest.fixture(scope="module")
def road():
    return load_track("dart-road")


def test_halfplane_region_seeded_on_the_plan_contains_the_ego(road):
    """static-obstacle (Plan A, halfplane): the ego half-way out of its lane, 16 m behind the
    parked car, swerving left at 7.5 m/s. The region is seeded 0.5 s ahead on the plan, beside
    the car's inflated corner; it must still contain the ego (was: the strip beside the car,
    the ego 0.7 m outside it — no braking, then QP failures and a fallback plan off the road)."""
    layer = ObstacleLayer(road, lambda s: np.full(np.shape(s), 7.5), ego_length=4.5,
                          ego_width=1.8, N=N, dt=DT, max_rows=M,
                          config=ObstacleConfig(backend="halfplane"), d_ref=-1.75)
    x = np.zeros(7)
    x[0], x[1], x[2], x[4], x[5] = -0.44, 1.4, 0.19, 7.5, 233.6   # e1, de1, e2, vx, s
    X = np.tile(x, (N + 1, 1))
    X[:, 5] = x[5] + x[4] * DT * np.arange(N + 1)
    out = layer.step([OpponentObs(250.0, -1.75, 0.0, 0.0, 4.5, 1.8)], 0.0, 0.0, x, X)
    reg = out.region
    assert reg is not None and reg.seed[0] > x[5] + 3.0   # seeded ahead, on the plan
    assert reg.contains([x[5], x[0]])
    assert reg.contains(reg.seed)
    assert not reg.contains([250.0 - 2.25 - 2.75 + 0.05, -1.75])  # inside the inflated car
