"""scripts/measured_campaign.py: its per-run row, verdicts and table (no runs)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_repo_script


@pytest.fixture(scope="module")
def mc():
    return load_repo_script("scripts/measured_campaign.py")


def _result(folder: Path, run_id: str, **kw) -> dict:
    res = {"completed": True, "boundary_violations": 0, "collisions": 0, "fallback_cycles": 1,
           "capped_cycles": 2, "infeasible_cycles": 0, "lap_time_s": 40.0, "sim_time_s": 40.0,
           "wall_time_s": 10.0, "plan_ms": {"median": 1.5, "p99": 4.0, "max": 9.0},
           "plan_cpu_ms": {"median": 1.4, "p99": 3.0}, "stop_reason": "completed",
           "provenance": {"code": "abc"}} | kw
    (folder / "runs" / run_id).mkdir(parents=True)
    (folder / "runs" / run_id / "result.json").write_text(json.dumps(res))
    return {"run_id": run_id, "status": "ok", "track": "/x/Monza.csv", "controller": "plan-a"}


def test_row_verdicts_and_table(mc, tmp_path):
    good = mc._row(tmp_path, _result(tmp_path, "a1"), {"a1": 3.5})
    assert good["realtime_factor"] == pytest.approx(4.0) and good["track"] == "Monza"
    assert mc.clean(good) and mc.fast(good)
    slow = mc._row(tmp_path, _result(tmp_path, "a2", wall_time_s=20.0), {})
    assert mc.clean(slow) and not mc.fast(slow)                 # 2x real time only
    hit = mc._row(tmp_path, _result(tmp_path, "a3", boundary_violations=1), {})
    assert not mc.clean(hit)
    crash = mc._row(tmp_path, _result(tmp_path, "a4", collisions=1), {})
    assert not mc.clean(crash)
    meta = {"code": ["abc"], "made": "now", "cpus": 2, "load_start": 1.0, "load_end": 2.0,
            "load_min": 1.0, "load_max": 3.5}
    text = mc.markdown({"real": {"name": "c", "config": "x.yaml", "workers": 1, "runs": 5,
                                 "rows": [good, slow, hit, crash]}}, meta)
    assert "4 of 5 runs of the grid finished" in text
    assert "2 of 4 clean" in text and "3 of 4 at least 3x" in text
    assert "| Monza | plan-a | yes | 0 | 0 | 1 / 2 | 40.0 | 4.00 | 1.50 / 4.00 / 9.0 | " \
           "1.40 / 3.00 | 3.50 |" in text
