"""ObstacleLayer (dartmpc.control.traffic.obstacles): the convex region of a static scene."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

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


_FIRST_PLAN_COMPILES = r"""
import gc, sys
from numba.core.registry import CPUDispatcher
from dartmpc.sim.run import prepare
from dartmpc.sim.scenario import load_scenario
from dartmpc.sim.simulator import simulate

def signatures():
    return {f"{d.py_func.__module__}.{d.py_func.__qualname__}": len(d.signatures)
            for d in gc.get_objects()
            if isinstance(d, CPUDispatcher) and d.py_func.__module__.startswith("dartmpc")}

env = prepare(load_scenario("overtake-turn").with_overrides(
    {"controller": "plan-a", "compensation": "full", "compute_delay": "paper",
     "actuation_delay": 0.03, "seed": 0}))
before = signatures()

class Stop(Exception):
    pass

class First:
    def __getattr__(self, name):
        return getattr(env.controller, name)
    def plan(self, *args, **kwargs):
        out = env.controller.plan(*args, **kwargs)
        after = signatures()
        new = sorted(k for k, n in after.items() if n != before.get(k, 0))
        print("NEW:" + ",".join(new))
        # the planner ran in this call (the opponent in range), so its kernel was used
        print("USED:%d" % after.get("dartmpc.planning.kernels.best_candidate", 0))
        raise Stop

try:
    simulate(env.plant, First(), env.delay, track=env.track, reference=env.reference,
             x0=env.x0, config=env.config, rng=env.rng, opponents=env.opponents)
except Stop:
    pass
"""


@pytest.mark.skipif(not importlib.util.find_spec("numba"), reason="needs numba (extra fast)")
def test_first_plan_after_construction_compiles_nothing_new():
    """Issue 19: Plan A in overtake-turn (the paper's delays: no cycle budget, so the region
    backend loads lazily) has the opponent in range from the first cycle; that cycle's
    planner stage took 22-23 ms CPU (later ones 1-3 ms) loading the Frenet planner's
    candidate kernel from numba's cache. Every compiled dartmpc kernel the first plan() call
    uses is loaded at construction: no dispatcher gains a signature in that call. In a fresh
    process (a pytest worker may have loaded the kernels in an earlier test)."""
    env = {k: v for k, v in os.environ.items() if k != "DARTMPC_NO_NUMBA"}
    run = subprocess.run([sys.executable, "-c", _FIRST_PLAN_COMPILES], capture_output=True,
                         text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith(("NEW:", "USED:"))]
    assert lines == ["NEW:", "USED:1"], (lines, run.stderr[-2000:])


def _numpy_rows(layer, pred, X):
    """The layer's collision rows of ``pred`` on the nominal ``X`` by the numpy path (the
    compiled kernel switched off for the call)."""
    kernel, layer._rows_kernel = layer._rows_kernel, None
    try:
        return layer._collision_rows(pred, X, None)
    finally:
        layer._rows_kernel = kernel


@pytest.mark.skipif(not importlib.util.find_spec("numba"), reason="needs numba (extra fast)")
@pytest.mark.parametrize("name", ["dart-gp", "dart-road"])
def test_compiled_collision_rows_are_the_numpy_paths_to_the_bit(name):
    """Issue 19 (pa3): the layer's collision rows in one compiled loop
    (``kernels.layer_collision_rows``) equal ``collision_step_rows``' (the numpy path) bit
    for bit — on a closed circuit across the lap's end and on an open road, one to five
    opponents ahead, behind, beside and at the nominal's centre (the ray's fallback), with
    and without the opponents' lateral drift — and a NaN prediction still takes the numpy
    path (its result, not the kernel's)."""
    from dartmpc.planning.prediction import Prediction

    tr = load_track(name)
    layer = ObstacleLayer(tr, lambda s: np.full(np.shape(s), 20.0), ego_length=4.6,
                          ego_width=2.0, N=N, dt=DT, max_rows=M,
                          config=ObstacleConfig(backend="halfplane"))
    assert layer._rows_kernel is not None
    L = tr.length if tr.closed else None
    rng = np.random.default_rng(3)
    t = DT * np.arange(N + 1)
    starts = (tr.length - 20.0, 5.0, 900.0) if tr.closed else (5.0, 150.0, tr.length - 40.0)
    checked = 0
    for s0 in starts:
        for trial in range(10):
            v = rng.uniform(3.0, 50.0)
            X = np.zeros((N + 1, 7))
            X[:, 5] = s0 + v * t
            X[:, 0] = rng.uniform(-2, 2) + np.cumsum(rng.normal(0.0, 0.05, N + 1))
            n = 1 + trial % 5
            gaps = rng.choice([-12.0, 0.0, 3.0, 8.0, 25.0, 55.0, 90.0], size=n)
            vs = rng.uniform(0.0, 40.0, n)
            s = (s0 + gaps)[:, None] + vs[:, None] * t[None, :]
            if L is not None:
                s = np.mod(s, L)
            e = rng.uniform(-3, 3, n)[:, None] + rng.uniform(-1, 1, n)[:, None] * t[None, :]
            if trial == 0:   # an opponent exactly at the nominal's centre
                s[0], e[0] = (np.mod(X[:, 5], L) if L is not None else X[:, 5]), X[:, 0]
            pred = Prediction(t=t, s=s, e=e, vs=np.repeat(vs[:, None], N + 1, 1),
                              ve=np.zeros((n, N + 1)), length=np.full(n, 4.6),
                              width=rng.uniform(1.8, 2.2, n), track_length=L)
            got = layer._collision_rows(pred, X, None)
            want = _numpy_rows(layer, pred, X)
            assert got.A.shape == want.A.shape == (N, n, 7)
            assert got.A.tobytes() == want.A.tobytes(), (s0, trial)
            assert got.b.tobytes() == want.b.tobytes(), (s0, trial)
            checked += 1
    assert checked == 30
    bad = Prediction(t=t, s=np.full((1, N + 1), np.nan), e=np.zeros((1, N + 1)),
                     vs=np.zeros((1, N + 1)), ve=np.zeros((1, N + 1)), length=np.ones(1),
                     width=np.ones(1), track_length=L)
    X = np.zeros((N + 1, 7))
    X[:, 5] = 100.0 + 10.0 * t
    assert layer._compiled_collision_rows(bad, X, np.ones(1), np.ones(1)) is None
    got = layer._collision_rows(bad, X, None)
    want = _numpy_rows(layer, bad, X)
    assert got.A.tobytes() == want.A.tobytes() and got.b.tobytes() == want.b.tobytes()
