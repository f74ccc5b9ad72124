"""The example scripts of the Python API run, and do what they say."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import numpy as np
from conftest import run_cli

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _run_script(name: str, *args: str) -> None:
    old = sys.argv
    sys.argv = [name, *args]
    try:
        runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    finally:
        sys.argv = old


def test_the_hand_wired_loop_gives_the_cli_trajectory(tmp_path, capsys):
    """Same seed, same trajectory to 1e-9: the public API is the CLI's controller."""
    sc = tmp_path / "short-lap.yaml"
    sc.write_text("name: short-lap\ntrack: dart-short\ncontroller: plan-a\ncompensation: full\n"
                  "compute_delay: paper\nactuation_delay: 0.03\nseed: 0\nt_max: 6.0\n")
    res = run_cli("run", str(sc), "--out", str(tmp_path / "cli"), "--json")
    assert res.code == 0, res.stderr
    cli = np.genfromtxt(tmp_path / "cli" / "trajectory.csv", delimiter=",", names=True)
    _run_script("hand_wired_loop.py", "--t-max", "6", "--save", str(tmp_path / "api.npz"))
    api = np.load(tmp_path / "api.npz")
    assert len(api["t"]) == len(cli["time"]) == 601
    np.testing.assert_allclose(api["t"], cli["time"], rtol=0, atol=1e-12)
    cols = ("x", "y", "psi", "vx", "vy", "r", "delta_actual")
    np.testing.assert_allclose(api["state"], np.column_stack([cli[c] for c in cols]),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(api["u_cmd"], np.column_stack([cli["delta_cmd"], cli["pedal"]]),
                               rtol=0, atol=1e-9)
    assert float(np.ptp(cli["x"])) > 100.0                   # it drove, not stood


def test_plan_a_drives_a_foreign_plant_in_real_time(capsys):
    """The kinematic-bicycle car of the example, 10 s on the wall clock with a planning
    thread: it drives along the circuit without leaving it, the plans keep coming, and the
    low-level loop reports what it achieved (consistent counts; the rate itself depends on
    the machine's load and is reported, not asserted)."""
    import json

    capsys.readouterr()
    _run_script("foreign_plant_realtime.py", "--duration", "10")
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["boundary_violations"] == 0, out
    assert out["lap_progress"] > 0.05, out               # 10 s of a ~37 s lap
    assert out["cycles"] >= 10 and out["counters"]["plans_arrived"] == out["cycles"], out
    assert out["compute_ms"]["median"] > 0 and out["delay_bound"]["coverage"] > 0.5, out
    ll = out["low_level"]
    assert ll["target_hz"] == 100.0
    assert ll["ticks_issued"] + ll["ticks_missed"] == 1000, ll   # every 10 ms slot accounted
    assert ll["achieved_hz"] == ll["ticks_issued"] / 10.0 and ll["ticks_issued"] > 0, ll
    assert 0 <= ll["late_ticks"] <= ll["ticks_issued"], ll
    # one command per slot at most: no burst of catch-up ticks after a stall
    assert ll["tick_interval_ms"]["median"] >= 5.0, ll
