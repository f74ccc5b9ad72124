"""benchmarks/guard_replay.py: a short run's guard QPs captured, then replayed to the same solves.

The tool's A/B numbers (docs/tuning.md, "Plan B") are only worth something if ``replay`` on
main's settings is the run's own solves: the same QP data, warm starts and dual resets in the
same order. One second of ``overtake-turn`` with the slow car 40 m closer (Plan B, the paper's
delays: no wall-clock budget, so every solve is deterministic).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from conftest import load_repo_script

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def gr():
    return load_repo_script("benchmarks/guard_replay.py")


def _short_scenario(folder: Path) -> Path:
    text = (ROOT / "src" / "dartmpc" / "data" / "scenarios" / "overtake-turn.yaml").read_text()
    for old, new in (("name: overtake-turn", "name: guard-replay-short"),
                     ("t_max: 12.0", "t_max: 1.0"),
                     ("s: 1470.0, e: 0.0, v: 17.0", "s: 1440.0, e: 0.0, v: 25.0")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = folder / "guard-replay-short.yaml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def captured(gr, tmp_path_factory):
    folder = tmp_path_factory.mktemp("guard_replay")
    out = folder / "short.pkl"
    summary = gr.capture(str(_short_scenario(folder)), 0, "race-car", out)
    return summary, out, pickle.loads(out.read_bytes())


def test_replay_reproduces_the_captured_solves(gr, captured):
    summary, _, calls = captured
    assert summary["calls"] == len(calls) >= 5 and summary["collisions"] == 0
    assert summary["iterations_sum"] == sum(c["iterations"] for c in calls)
    assert any(c["cold"] for c in calls) and not all(c["cold"] for c in calls)
    replayed = gr.replay(calls, {})
    assert len(replayed) == len(calls)
    for i, (c, (sol, _ms)) in enumerate(zip(calls, replayed)):
        assert (sol.ok, sol.iterations) == (c["ok"], c["iterations"]), i
        if c["ok"]:
            np.testing.assert_allclose(sol.u, c["u"], rtol=0.0, atol=1e-9, err_msg=str(i))
    # the comparison tells the run's chain from another: without the recorded primal warm
    # starts (or with every dual reset) the same QPs take other iteration counts
    for broken in ([dict(c, warm_x=None, warm_u=None) for c in calls],
                   [dict(c, cold=True) for c in calls]):
        assert [s.iterations for s, _ in gr.replay(broken, {})] != [c["iterations"]
                                                                    for c in calls]
    # a variant reaches the QPs
    assert [s.iterations for s, _ in gr.replay(calls, {"check_termination": 25})] != [
        c["iterations"] for c in calls]


def test_replay_command_reports_the_run_and_refuses_bad_input(gr, captured, capsys):
    summary, out, calls = captured
    assert gr.main(["replay", str(out), "--set", "eps_rel=3e-5"]) == 0
    rep = json.loads(capsys.readouterr().out)
    main, variant = rep["variants"]
    assert rep["calls"] == summary["calls"]
    assert main["variant"] == "main" and main["failed"] == sum(not c["ok"] for c in calls)
    assert main["iterations"]["sum"] == summary["iterations_sum"]
    assert main["iterations"]["max"] == summary["iterations_max"]
    assert main["steer_diff_max_rad"] == 0.0
    assert variant["variant"] == "eps_rel=3e-5"
    for argv in (["replay", str(out), "--set", "no_such_field=1"],
                 ["replay", str(out.with_name("missing.pkl"))]):
        with pytest.raises(SystemExit) as exc:
            gr.main(argv)
        assert exc.value.code == 2
        assert "error:" in capsys.readouterr().err.strip().splitlines()[-1]
