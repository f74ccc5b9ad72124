"""TubeSchedule.at: plain-Python bisection picks the bins np.searchsorted / np.clip pick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.tube.robust import TubeConfig, TubeSchedule

CONFIGS = [TubeConfig(), TubeConfig(kappa_edges=(0.01, 0.03, 0.08)),
           TubeConfig(speed_edges=(2.0, 7.5), kappa_edges=(0.02,))]


def labelled(cfg: TubeConfig) -> TubeSchedule:
    """A schedule whose 'tubes' are their (i, j) labels: ``at`` only indexes."""
    ni, nj = len(cfg.speed_edges) - 1, len(cfg.kappa_edges) + 1
    return TubeSchedule(config=cfg, dt=0.05,
                        tubes=tuple(tuple((i, j) for j in range(nj)) for i in range(ni)))


def reference_bins(cfg: TubeConfig, vx: float, kappa: float) -> tuple[int, int]:
    i = int(np.clip(np.searchsorted(cfg.speed_edges, vx, side="right") - 1, 0,
                    len(cfg.speed_edges) - 2))
    return i, int(np.searchsorted(cfg.kappa_edges, abs(kappa), side="right"))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(range(len(CONFIGS))),
       st.floats(-20.0, 120.0) | st.just(math.nan), st.floats(-0.2, 0.2) | st.just(math.nan))
def test_bins_match_searchsorted(c, vx, kappa):
    cfg = CONFIGS[c]
    assert labelled(cfg).at(vx, kappa) == reference_bins(cfg, vx, kappa)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_edges_belong_to_the_upper_bin_and_ends_clip(cfg):
    sched = labelled(cfg)
    for v in (*cfg.speed_edges, -1.0, 0.0, 1e9, math.inf, -math.inf, math.nan):
        for k in (0.0, *cfg.kappa_edges, *(-e for e in cfg.kappa_edges), 1.0, math.nan):
            assert sched.at(v, k) == reference_bins(cfg, v, k)
    assert sched.at(cfg.speed_edges[1]) == (min(1, len(sched.tubes) - 1), 0)
    assert sched.at(np.float64(cfg.speed_edges[-1]), np.float64(0.0)) == (len(sched.tubes) - 1, 0)
