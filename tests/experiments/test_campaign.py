"""Campaigns: config validation, local vs. Dask LocalCluster equality, kill-and-resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from dartmpc.errors import ConfigError, DartError
from dartmpc.experiments import campaign as cp
from dartmpc.experiments.campaign import CampaignConfig, run_campaign, wilson_interval

#: A small but real campaign: short pure-pursuit runs on the tight circuit.
SMALL = {
    "name": "small", "scenario": "lap", "tracks": ["dart-short"],
    "controllers": ["pure-pursuit"], "compensations": ["none"],
    "compute_delays": ["const:0.02", "paper"], "actuation_delays": [0.0, 0.05],
    "seeds": [0], "t_max": 4.0,
}
#: Columns that depend on the wall clock, not on the simulated run.
WALL = {"wall_time_s", "mpc_ms_median", "mpc_ms_p99", "plan_ms_median", "plan_ms_p99",
        "qp_ms_median", "qp_ms_p99"}


def _table(path: Path) -> list[dict[str, str]]:
    with (path / "results.csv").open() as fh:
        return [{k: v for k, v in row.items() if k not in WALL} for row in csv.DictReader(fh)]


def test_config_validation_names_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'trakcs'"):
        CampaignConfig.from_dict({"trakcs": ["dart-gp"]})
    with pytest.raises(ConfigError, match="actuation_delays"):
        CampaignConfig.from_dict({"actuation_delays": [-0.1]})
    with pytest.raises(ConfigError, match="seeds"):
        CampaignConfig.from_dict({"seeds": ["zero"]})
    with pytest.raises(ConfigError, match="no such file"):
        CampaignConfig.load(tmp_path / "missing.yaml")


def test_grid_is_full_factorial_with_stable_ids():
    cfg = CampaignConfig.from_dict(SMALL | {"seeds": [0, 1]})
    runs = cfg.runs()
    assert len(runs) == 1 * 1 * 1 * 2 * 2 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in runs] == [r.run_id for r in CampaignConfig.from_dict(SMALL | {"seeds": [0, 1]}).runs()]


def test_wilson_interval_brackets_the_rate():
    lo, hi = wilson_interval(3, 10)
    assert lo < 0.3 < hi and 0 <= lo and hi <= 1
    assert wilson_interval(0, 20)[0] == 0.0
    for n in range(1, 40):     # the rate stays inside its interval at 0 and 1 (roundoff)
        assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0


def test_failed_run_is_recorded_not_raised(tmp_path, monkeypatch):
    import dartmpc.sim.run as run_mod

    def broken(*_a, **_k):
        raise RuntimeError("the run broke half-way (no such file)")

    monkeypatch.setattr(run_mod, "run_scenario", broken)
    cfg = CampaignConfig.from_dict(SMALL | {"actuation_delays": [0.0], "compute_delays": ["paper"]})
    rows = run_campaign(cfg, tmp_path, workers=1)
    assert len(rows) == 1 and rows[0]["status"] == "error"
    assert "file" in rows[0]["error"]
    assert (tmp_path / "results.csv").is_file() and (tmp_path / "summary.md").is_file()


def test_local_and_dask_local_cluster_give_the_same_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    cfg = CampaignConfig.from_dict(SMALL)
    run_campaign(cfg, tmp_path / "local", workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        run_campaign(cfg, tmp_path / "dask", executor=f"dask:{cluster.scheduler_address}")
    local, dask = _table(tmp_path / "local"), _table(tmp_path / "dask")
    assert len(local) == 4
    assert all(r["status"] == "ok" for r in local)
    assert local == dask


def test_killed_campaign_resumes_without_repeating_finished_runs(tmp_path, monkeypatch):
    cfg_path = tmp_path / "c.yaml"
    cfg_path.write_text(yaml.safe_dump(SMALL | {"seeds": [0, 1], "actuation_delays": [0.0]}))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dartmpc.cli", "sweep", str(cfg_path), "--workers", "1",
         "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "runs").glob("*.json"))) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert 1 <= len(before) < 4, "the campaign must be killed half-way"

    executed = []
    real = cp.execute_run
    monkeypatch.setattr(cp, "execute_run", lambda spec, o=None: executed.append(spec) or real(spec, o))
    rows = run_campaign(CampaignConfig.load(cfg_path), out, workers=1)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert len(executed) == 4 - len(before)
    assert not {s.run_id + ".json" for s in executed} & set(before)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert all(after[name] == mtime for name, mtime in before.items())


def test_report_numbers_are_the_runs_numbers(tmp_path):
    from dartmpc.experiments.paper import TABLE, format_cell, table_markdown

    spec = CampaignConfig.from_dict(SMALL | {"compute_delays": ["paper"],
                                             "actuation_delays": [0.03]}).runs()[0]
    row = cp.execute_run(spec, str(tmp_path))
    cp.store_row(tmp_path, row)
    result = json.loads((tmp_path / "runs" / spec.run_id / "result.json").read_text())
    line = table_markdown([(spec, row)]).splitlines()[-1]
    cells = [c.strip() for c in line.strip("|").split("|")][2:]
    for (key, _, fmt), cell in zip(TABLE, cells):
        value = result.get(key)
        if key == "delay_bound_coverage":
            value = result["delay_bound"]["coverage"]
        elif key.endswith("_ms_median"):
            value = result[key[: -len("_median")]]["median"]
        elif key == "collisions" and result["min_gap_m"] is None:
            value = None  # not applicable without opponents
        assert cell == format_cell(value, fmt), key


@pytest.mark.parametrize(("change", "match"), [
    ({"actuation_delays": [float("nan")]}, "finite"),
    ({"seeds": [-1]}, "seeds"),
    ({"t_max": -4.0}, "t_max"),
    ({"controllers": ["plan-z"]}, "unknown controller 'plan-z'"),
    ({"tracks": ["no-such-track"]}, "no-such-track"),
    ({"scenario": "no-such-scenario"}, "no-such-scenario"),
    ({"compensations": ["most"]}, "compensation mode 'most'"),
    ({"compute_delays": ["trace:/no/such/file.csv"]}, "no such file"),
    ({"actuation_delays": [5.0]}, "actuation_delay"),
])
def test_invalid_grids_are_refused_before_any_run(tmp_path, change, match):
    with pytest.raises(DartError, match=match):
        run_campaign(CampaignConfig.from_dict(SMALL | change), tmp_path / "out", workers=1)
    assert not (tmp_path / "out").exists()


def test_a_huge_grid_needs_confirmation(tmp_path):
    cfg = CampaignConfig.from_dict(SMALL | {"seeds": list(range(1000)),
                                            "actuation_delays": [0.0, 0.05, 0.1]})
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="6000 runs.*--yes"):
        run_campaign(cfg, tmp_path / "out", workers=1)
    assert time.perf_counter() - t0 < 5.0
    assert cp.check_campaign(cfg, confirm=True) == 6000


def test_actuation_axes_paired_or_crossed_and_old_ids_kept():
    import hashlib
    from dataclasses import asdict

    arms = {"assumed_actuation_delays": [None, 0.03, "auto"],
            "assumed_steering_lags": [None, 11, "auto"], "steering_lags": [5, None]}
    paired = CampaignConfig.from_dict(SMALL | arms | {"paired_assumptions": True}).runs()
    crossed = CampaignConfig.from_dict(SMALL | arms).runs()
    assert len(paired) == 4 * 2 * 3 and len(crossed) == 4 * 2 * 9
    assert {(r.assumed_actuation_delay, r.assumed_steering_lag) for r in paired} == {
        (None, None), (0.03, 11.0), ("auto", "auto")}
    assert len({r.run_id for r in crossed}) == len(crossed)
    old = CampaignConfig.from_dict(SMALL).runs()[0]
    blob = {k: v for k, v in asdict(old).items()
            if k not in ("steering_lag", "assumed_actuation_delay", "assumed_steering_lag",
                         "vehicle", "plant", "calibration", "fault")}
    assert old.run_id == hashlib.sha1(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:12]
    for bad in ({"assumed_actuation_delays": ["soon"]}, {"steering_lags": [0]},
                {"steering_lags": ["auto"]}, {"paired_assumptions": "yes"},
                {"paired_assumptions": True, "assumed_steering_lags": [None]} | {
                    "assumed_actuation_delays": [None, "auto"]}):
        with pytest.raises(ConfigError):
            CampaignConfig.from_dict(SMALL | bad)


def test_stale_cached_runs_are_recomputed_never_reused(tmp_path, monkeypatch):
    import dartmpc.provenance as prov

    scenario = tmp_path / "short.yaml"
    scenario.write_text("track: dart-short\ncontroller: pure-pursuit\nt_max: 1.0\n")
    cfg = CampaignConfig.from_dict({"name": "c", "scenario": str(scenario),
                                    "compensations": ["none"], "compute_delays": ["const:0.02"],
                                    "actuation_delays": [0.0], "tracks": [""]})
    executed = []
    real = cp.execute_run
    monkeypatch.setattr(cp, "execute_run",
                        lambda spec, o=None: executed.append(spec) or real(spec, o))
    out = tmp_path / "out"

    def runs() -> int:
        executed.clear()
        rows = run_campaign(cfg, out, workers=1)
        assert [r["status"] for r in rows] == ["ok"]
        return len(executed)

    assert runs() == 1
    assert runs() == 0                                    # same code, install and inputs
    monkeypatch.setattr(prov, "fingerprint_id", lambda: "other-code-or-extras")
    assert runs() == 1                                    # another code / install: recomputed
    assert runs() == 0
    scenario.write_text("track: dart-short\ncontroller: pure-pursuit\nt_max: 1.5\n")
    assert runs() == 1                                    # the scenario file changed
    stored = json.loads(next((out / "runs").glob("*.json")).read_text())
    assert stored["sim_time_s"] == pytest.approx(1.5)


def test_cache_key_covers_code_backends_and_versions(monkeypatch):
    import dartmpc.provenance as prov

    spec = cp.RunSpec("lap", "dart-short", "plan-a", "full", "paper", 0.03, 0)
    key = cp.cache_key(spec)
    assert key == cp.cache_key(spec)
    info = prov.provenance()
    assert set(info) == {"dartmpc", "code", "backends", "versions"}
    assert set(info["backends"]) == {"numba", "pydrake"} and len(info["code"]) == 64
    monkeypatch.setattr(prov, "_provenance", lambda: json.dumps(info | {"backends": {
        "numba": not info["backends"]["numba"], "pydrake": info["backends"]["pydrake"]}}))
    assert cp.cache_key(spec) != key                      # numba present / absent differs


def test_outputs_with_auto_assumptions(tmp_path):
    """The tidy table and its parquet copy take the mixed number / "auto" columns."""
    rows = [{k: None for k in cp.TABLE_COLUMNS} | {
        "run_id": f"r{i}", "controller": "plan-a", "compensation": "full",
        "compute_delay": "paper", "actuation_delay": 0.1, "status": "ok", "completed": True,
        "lap_time_s": 38.4, "boundary_violations": 0, "collisions": 0,
        "assumed_actuation_delay": a, "assumed_steering_lag": a}
        for i, a in enumerate([None, 0.03, "auto"])]
    cp.write_outputs(rows, tmp_path)
    md = (tmp_path / "summary.md").read_text()
    assert "auto / auto" in md and "0.03 / 0.03" in md and "— / —" in md
    pytest.importorskip("pyarrow")
    import pandas as pd

    df = pd.read_parquet(tmp_path / "results.parquet")
    assert list(df["assumed_actuation_delay"].fillna("-")) == ["-", "0.03", "auto"]
