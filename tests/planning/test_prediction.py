"""Opponent prediction: constant velocity, wrap-around on closed tracks, the registry."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import ConfigError
from dartmpc.planning.prediction import (
    ConstantVelocityPredictor,
    make_predictor,
    predict_constant_velocity,
    predictor_names,
    register_predictor,
    signed_gap,
)


@dataclass(frozen=True)
class OpponentObs:  # same fields as dartmpc.control.base.OpponentObs (the planner duck-types)
    s: float
    e: float
    vs: float
    ve: float
    length: float
    width: float


def test_accepts_the_controller_observation_type():
    try:
        from dartmpc.control.base import OpponentObs as Real
    except Exception as exc:  # noqa: BLE001 - another module in progress must not hide ours
        pytest.skip(f"dartmpc.control.base not importable: {exc}")
    p = predict_constant_velocity([Real(1.0, 0.5, 2.0, 0.0, 4.0, 2.0)], [0.0, 1.0])
    np.testing.assert_allclose(p.s[0], [1.0, 3.0])


def test_constant_velocity_straight_line():
    opp = OpponentObs(s=10.0, e=-1.0, vs=20.0, ve=0.5, length=4.6, width=2.0)
    p = predict_constant_velocity([opp], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(p.s[0], [10.0, 20.0, 30.0])
    np.testing.assert_allclose(p.e[0], [-1.0, -0.75, -0.5])
    np.testing.assert_allclose(p.vs[0], 20.0)
    assert p.n == 1 and p.length[0] == 4.6 and p.width[0] == 2.0


def test_wraps_around_closed_track():
    opp = OpponentObs(s=990.0, e=0.0, vs=30.0, ve=0.0, length=4.6, width=2.0)
    p = predict_constant_velocity([opp], np.arange(0, 2.01, 0.5), track_length=1000.0)
    np.testing.assert_allclose(p.s[0], [990.0, 5.0, 20.0, 35.0, 50.0])
    assert np.all((p.s >= 0) & (p.s < 1000.0))
    # the wrapped prediction is still 30 m/s of progress per second
    np.testing.assert_allclose(signed_gap(p.s[0, 1:], p.s[0, :-1], 1000.0), 15.0)


@settings(max_examples=50, deadline=None)
@given(
    s=st.floats(0, 999.9), a=st.floats(-500, 500), L=st.floats(100, 5000),
)
def test_signed_gap_is_shortest_and_consistent(s, a, L):
    s = s % L
    g = signed_gap((s + a) % L, s, L)
    assert -L / 2 - 1e-9 <= g < L / 2 + 1e-9
    assert abs(((g - a) / L) - round((g - a) / L)) < 1e-9  # same point modulo L


def test_empty_opponents_and_bad_grid():
    p = predict_constant_velocity([], [0.0, 0.1])
    assert p.s.shape == (0, 2) and p.n == 0
    with pytest.raises(ConfigError):
        predict_constant_velocity([], [0.2, 0.1])
    with pytest.raises(ConfigError):
        predict_constant_velocity(
            [OpponentObs(float("nan"), 0.0, 0.0, 0.0, 4.0, 2.0)], [0.0]
        )


def test_registry_builds_and_rejects():
    assert "constant-velocity" in predictor_names()
    assert isinstance(make_predictor("constant-velocity"), ConstantVelocityPredictor)

    class Static:
        name = "static"

        def predict(self, opponents, t_grid, *, track_length=None):
            opp = [OpponentObs(o.s, o.e, 0.0, 0.0, o.length, o.width) for o in opponents]
            return predict_constant_velocity(opp, t_grid, track_length=track_length)

    register_predictor("static-test", Static)
    p = make_predictor("static-test").predict(
        [OpponentObs(5.0, 1.0, 10.0, 0.0, 4.0, 2.0)], [0.0, 1.0]
    )
    np.testing.assert_allclose(p.s[0], [5.0, 5.0])
    with pytest.raises(ConfigError, match="unknown predictor"):
        make_predictor("nope")


@pytest.mark.parametrize("grid", [[], [0.0, np.nan], [0.0, 1.0, 0.5], [-0.1, 0.0],
                                  [0.0, np.inf], [[0.0, 1.0], [0.5, 2.0]]])
def test_bad_time_grids_are_refused(grid):
    """Empty, non-finite, descending (also across rows of a 2-D grid, ravelled) or negative
    prediction times: ConfigError (issue 19, pa3: the check without numpy's wrappers)."""
    opp = [SimpleNamespace(s=10.0, e=0.0, vs=5.0, ve=0.0, length=4.5, width=1.9)]
    with pytest.raises(ConfigError, match="time grid"):
        predict_constant_velocity(opp, grid)


def test_repeated_times_are_accepted():
    opp = [SimpleNamespace(s=10.0, e=0.0, vs=5.0, ve=0.0, length=4.5, width=1.9)]
    pred = predict_constant_velocity(opp, [0.0, 0.0, 1.0])
    assert pred.s.tolist() == [[10.0, 10.0, 15.0]]
