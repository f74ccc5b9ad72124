"""The fault campaign: the sweep's ``faults`` axis and the report's first-failure and Wilson
interval logic (on a synthetic table), bad fault axes refused."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from scipy.stats import binomtest

from dartmpc.errors import ConfigError
from dartmpc.experiments import fault_report as fr
from dartmpc.experiments.campaign import CampaignConfig, RunSpec, write_outputs


def test_the_faults_axis_expands_one_run_per_level_and_keeps_old_ids():
    cfg = CampaignConfig.from_dict({
        "scenario": "lap", "tracks": ["dart-short"], "compensations": ["full", "none"],
        "seeds": [0, 1],
        "faults": [{"kind": "compute_spike", "s": 100, "cycles": 3, "levels": [0, 5, 10]},
                   {"kind": "friction_drop", "s": 100, "length": 50, "level": 0.3}]})
    runs = cfg.runs()
    assert len(runs) == 4 * 2 * 2
    faults = sorted({json.loads(r.fault)["level"] for r in runs
                     if json.loads(r.fault)["kind"] == "compute_spike"})
    assert faults == [0, 5, 10]
    plain = RunSpec("lap", "dart-short", "plan-a", "full", "paper", 0.03, 0)
    assert plain.run_id == RunSpec("lap", "dart-short", "plan-a", "full", "paper", 0.03, 0,
                                   fault=None).run_id
    assert len({r.run_id for r in runs}) == len(runs)


@pytest.mark.parametrize("axis, match", [
    ([{"kind": "compute_spike", "s": 1}], "levels"),
    ([{"kind": "compute_spike", "s": 1, "levels": []}], "non-empty"),
    ([{"kind": "meteor", "s": 1, "levels": [1]}], "unknown"),
    ([{"kind": "friction_drop", "s": 1, "levels": [2.0]}], "level"),
    ([{"kind": "dropped_cycles", "t": 1, "levels": [1, 1]}], "twice"),
    (["compute_spike"], "mapping"),
])
def test_bad_fault_axes_are_refused(axis, match):
    with pytest.raises(ConfigError, match=match):
        CampaignConfig.from_dict({"faults": axis})


def test_bad_fault_axis_cli_exits_2_with_one_line(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("faults:\n  - {kind: friction_drop, t: 2, levels: [0.2]}\n")
    code = (f"import sys; sys.argv = ['dartmpc', 'sweep', {str(p)!r}, '--out', "
            f"{str(tmp_path / 'o')!r}]; import dartmpc.cli as c; c.main()")
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True,
                       timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "friction_drop" in lines[0]


def _rows(label_kind, mode, level, n, fails, unavoidable=0, impact=None, minimal=None):
    """n ok runs at ``level``: the first ``fails`` violate, the first ``unavoidable`` of
    those are labelled unavoidable (impact / minimal speeds given)."""
    out = []
    for i in range(n):
        bad = i < fails
        out.append({"status": "ok", "compensation": mode, "fault_label": label_kind,
                    "fault_level": level, "fault": "x", "boundary_violations": int(bad),
                    "collisions": 0, "fault_unavoidable": bad and i < unavoidable,
                    "impact_speed_mps": impact if bad else None,
                    "min_impact_speed_mps": minimal if bad and i < unavoidable else 0.0})
    return out


def test_first_failure_level_and_wilson_intervals_on_a_synthetic_table():
    rows = []
    for lv in (1.0, 2.0, 4.0):
        rows += _rows("spike", "full", lv, 5, 2 if lv == 4.0 else 0)
        rows += _rows("spike", "none", lv, 5, 5 if lv >= 2.0 else 0)
        rows += _rows("spike", "computation", lv, 5, 0)
        rows += _rows("ice", "full", lv, 5, 5 if lv >= 2.0 else 0, unavoidable=5,
                      impact=12.0, minimal=11.5)
    rows.append({"status": "error", "compensation": "full", "fault_label": "spike",
                 "fault_level": 1.0, "fault": "x"})
    table = fr.level_table(rows)
    firsts = {(f["fault"], f["compensation"]): f for f in fr.first_failures(table)}
    full = firsts[("spike", "full")]
    assert full["first_failure_level"] == 4.0 and full["first_failure_rate"] == 0.4
    ci = binomtest(2, 5).proportion_ci(method="wilson")
    assert full["first_failure_ci95"] == pytest.approx((ci.low, ci.high))
    assert full["first_failure_ci95"] == pytest.approx((0.1176, 0.7693), abs=1e-4)
    assert firsts[("spike", "none")]["first_failure_level"] == 2.0
    comp = firsts[("spike", "computation")]
    assert comp["first_failure_level"] is None and comp["max_level"] == 4.0
    ice = firsts[("ice", "full")]
    assert ice["first_failure_level"] == 2.0 and ice["first_avoidable_failure_level"] is None
    assert full["first_avoidable_failure_level"] == 4.0
    lv1 = next(r for r in table if r["fault"] == "spike" and r["compensation"] == "full"
               and r["level"] == 1.0)
    assert lv1["runs"] == 6 and lv1["errors"] == 1 and lv1["failures"] == 0
    assert lv1["failure_rate_ci95"] == pytest.approx(
        tuple(binomtest(0, 5).proportion_ci(method="wilson")))
    ice2 = next(r for r in table if r["fault"] == "ice" and r["level"] == 2.0)
    assert ice2["braked_to_min"] == 5 and ice2["impact_speed_median_mps"] == 12.0
    md = fr.report_markdown(table, fr.first_failures(table))
    assert "| spike | 4: 0.40 [0.12, 0.77], avoidable from 4 | — (≤ 4) | 2: 1.00" in md


def test_the_sweep_writes_the_fault_report(tmp_path):
    rows = _rows("spike", "full", 1.0, 3, 1)
    for i, r in enumerate(rows):
        r.update(run_id=f"r{i}", controller="plan-a", compute_delay="paper",
                 actuation_delay=0.03, lap_time_s=None)
    write_outputs(rows, tmp_path)
    data = json.loads((tmp_path / "faults.json").read_text())
    assert data["first"][0]["first_failure_level"] == 1.0
    assert "spike" in (tmp_path / "faults.md").read_text()


@pytest.mark.slow
def test_a_fault_run_fills_the_fault_columns():
    from dartmpc.experiments.campaign import execute_run

    row = execute_run(RunSpec("lap", "dart-short", "plan-a", "full", "paper", 0.03, 0,
                              t_max=6.0, fault=json.dumps(
                                  {"kind": "friction_drop", "level": 0.6, "s": 100.0,
                                   "length": 80.0})))
    assert row["status"] == "ok", row["error"]
    assert row["fault_kind"] == "friction_drop" and row["fault_injected"] > 0
    assert row["fault_unavoidable"] in (True, False)
    assert row["fault_onset_speed_mps"] > 20


def test_fault_free_runs_are_level_0_of_every_fault():
    rows = _rows("spike", "full", 2.0, 2, 1) + _rows("ice", "full", 0.5, 2, 0)
    rows += [{"status": "ok", "compensation": "full", "fault": None, "boundary_violations": 0,
              "collisions": 0} for _ in range(3)]
    table = fr.level_table(rows)
    zero = [r for r in table if r["level"] == 0.0]
    assert sorted(r["fault"] for r in zero) == ["ice", "spike"]
    assert all(r["runs"] == 3 and r["failures"] == 0 for r in zero)
    cfg = CampaignConfig.from_dict({"faults": [None, {"kind": "dropped_cycles", "t": 1,
                                                      "levels": [2]}]})
    assert [r.fault is None for r in cfg.runs()] == [True, False]
