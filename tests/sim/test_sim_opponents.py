"""Scripted opponents: exact kinematics, footprints aligned with the track, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dartmpc.errors import ScenarioError
from dartmpc.sim.opponents import Opponent, OpponentSpec, SpeedEvent
from dartmpc.track import load_track


@pytest.fixture(scope="module")
def track():
    return load_track("dart-short")


def test_constant_speed(track):
    opp = Opponent(OpponentSpec("a", s=10.0, v=20.0), track)
    assert opp.kinematics(2.5) == (60.0, 20.0)


def test_hard_braking_event(track):
    # 20 m/s, brakes at 8 m/s^2 from t = 2 s to a stop at t = 4.5 s
    opp = Opponent(OpponentSpec("b", s=0.0, v=20.0, events=(SpeedEvent(2.0, -8.0, 0.0),)), track)
    assert opp.kinematics(2.0) == (40.0, 20.0)
    s, v = opp.kinematics(3.0)
    assert (s, v) == (pytest.approx(40.0 + 20.0 - 4.0), pytest.approx(12.0))
    assert opp.kinematics(4.5)[0] == pytest.approx(65.0)
    assert opp.kinematics(10.0) == (pytest.approx(65.0), pytest.approx(0.0))


def test_piecewise_profile_with_instant_change(track):
    evs = (SpeedEvent(1.0, math.inf, 10.0), SpeedEvent(2.0, 5.0, 20.0))
    opp = Opponent(OpponentSpec("c", s=0.0, v=5.0, events=evs), track)
    assert opp.kinematics(1.5) == (pytest.approx(5.0 + 5.0), pytest.approx(10.0))
    # accelerates 10 -> 20 at 5 m/s^2 over 2 s: 30 m
    assert opp.kinematics(4.0)[0] == pytest.approx(5.0 + 10.0 + 30.0)
    assert opp.kinematics(5.0) == (pytest.approx(65.0), pytest.approx(20.0))


def test_footprint_is_aligned_with_the_track_at_the_lateral_offset(track):
    opp = Opponent(OpponentSpec("d", s=300.0, e=1.5, kind="obstacle", length=4.0, width=2.0),
                   track)
    x, y, psi, v = opp.pose(7.0)
    assert v == 0.0
    s, e = track.to_frenet(np.array([[x, y]]))
    assert s[0] == pytest.approx(300.0, abs=1e-6) and e[0] == pytest.approx(1.5, abs=1e-6)
    assert psi == pytest.approx(float(track.heading(300.0)))
    c = np.array(opp.corners(7.0))
    assert np.hypot(*(c[0] - c[1])) == pytest.approx(4.0)
    assert np.hypot(*(c[1] - c[2])) == pytest.approx(2.0)


@pytest.mark.parametrize("kw", [
    {"kind": "truck"},
    {"length": 0.0},
    {"v": -1.0},
    {"kind": "obstacle", "v": 3.0},
    {"events": (SpeedEvent(2.0, -1.0, 0.0), SpeedEvent(1.0, -1.0, 0.0))},
])
def test_invalid_opponents_raise(kw):
    with pytest.raises(ScenarioError):
        OpponentSpec("x", s=0.0, **kw)
