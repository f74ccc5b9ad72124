"""run_scenario and `dartmpc run`: result keys, files, reproducibility, bad input -> exit 2."""

from __future__ import annotations

import json

import pytest

from dartmpc.sim.run import run_scenario

CONTRACT_KEYS = {
    "scenario", "track", "controller", "compensation", "finished", "clean", "off_track",
    "completed", "lap_time_s", "boundary_violations", "max_violation_m", "collisions",
    "min_gap_m", "rms_e1_m", "max_abs_e1_m", "mean_speed_mps", "plan_ms", "qp_ms", "mpc_ms",
    "infeasible_cycles", "fallback_cycles", "delay_bound", "sim_time_s", "wall_time_s",
}

SHORT = """
track: dart-short
controller: pure-pursuit
compute_delay: normal:0.03,0.01
actuation_delay: 0.02
t_max: 4.0
controller_config: {speed_scale: 0.8}
opponents:
  - {name: cone, kind: obstacle, s: 150.0, e: 3.0, length: 1.0, width: 1.0}
"""


@pytest.fixture(scope="module")
def short_yaml(tmp_path_factory):
    p = tmp_path_factory.mktemp("sc") / "short.yaml"
    p.write_text(SHORT)
    return p


def test_run_writes_results_and_is_reproducible(short_yaml, tmp_path):
    a = run_scenario(short_yaml, {"seed": 5}, out_dir=tmp_path / "a", progress=False)
    assert CONTRACT_KEYS <= set(a)
    assert a["finished"] is a["completed"] is False and a["lap_time_s"] is None
    assert a["off_track"] is False and a["clean"] is False and a["stop_reason"] == "t_max"
    assert a["sim_time_s"] == pytest.approx(4.0)
    assert a["min_gap_m"] is not None and a["min_gap_m"] > 0
    assert set(a["plan_ms"]) == {"median", "p99", "max"} and a["mpc_ms"] == a["plan_ms"]
    assert a["qp_ms"]["median"] is None  # pure pursuit solves no QP
    assert a["config"]["controller"] == "pure-pursuit" and a["config"]["seed"] == 5
    assert a["provenance"]["code"] and set(a["provenance"]["backends"]) == {"numba", "pydrake"}
    assert a["delay_bound"]["coverage"] == 0.0  # pure pursuit's bound is 0
    for f in ("result.json", "trajectory.csv", "trajectory.png", "signals.png", "delay.png"):
        assert (tmp_path / "a" / f).stat().st_size > 0
    saved = json.loads((tmp_path / "a" / "result.json").read_text())
    assert saved["counters"]["cycles"] == a["counters"]["cycles"] > 0
    header = (tmp_path / "a" / "trajectory.csv").read_text().splitlines()[0]
    assert header.startswith("time,x,y,psi,vx,vy,r,delta_cmd,delta_actual,pedal,s,e1,e2")
    run_scenario(short_yaml, {"seed": 5}, out_dir=tmp_path / "b", progress=False)
    run_scenario(short_yaml, {"seed": 6}, out_dir=tmp_path / "c", progress=False)
    csv = [(tmp_path / d / "trajectory.csv").read_bytes() for d in "abc"]
    assert csv[0] == csv[1]
    assert csv[0] != csv[2]


def test_cli_run_json(cli, short_yaml, tmp_path):
    res = cli("run", str(short_yaml), "--compute-delay", "const:0.02", "--seed", "1",
              "--json", "--out", str(tmp_path / "o"))
    assert res.code == 0, res.stderr
    out = res.json()
    assert CONTRACT_KEYS <= set(out)
    assert out["compensation"] == "full" and out["config"]["compute_delay"] == "const:0.02"
    assert "configuration:" in res.stderr and "controller=pure-pursuit" in res.stderr
    assert "ignored" in res.stderr  # pure pursuit ignores the default compensation 'full'
    assert out["warnings"] == [
        "controller pure-pursuit is delay-unaware: compensation 'full' is ignored"]
    assert (tmp_path / "o" / "result.json").is_file()


@pytest.mark.parametrize("args, needle", [
    (["no-such-scenario"], "unknown scenario"),
    (["lap", "--compute-delay", "bogus:1"], "bogus"),
    (["lap", "--compute-delay", "trace:/nonexistent/trace.csv"], "trace"),
    (["lap", "--actuation-delay", "-0.1"], "actuation_delay"),
    (["lap", "--controller", "nope"], "nope"),
    (["lap", "--compensation", "half"], "compensation"),
    (["lap", "--laps", "0"], "laps"),
])
def test_cli_bad_input_exits_2_with_one_line(cli, args, needle):
    res = cli("run", *args, "--json")
    assert res.code == 2
    assert res.stdout == ""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], res.stderr


@pytest.mark.slow
def test_lap_with_paper_delays_completes(tmp_path):
    res = run_scenario("lap", {"compute_delay": "paper", "actuation_delay": 0.03},
                       out_dir=tmp_path, progress=False)
    assert res["finished"] and res["lap_time_s"] > res["racing_line_lap_time_s"]


def _no_long_work(monkeypatch):
    """Fail the test if a racing line is planned or a calibration is made / read."""
    def boom(*_a, **_k):
        raise AssertionError("long work started before the settings were checked")

    monkeypatch.setattr("dartmpc.runtime.build.plan_racing_line", boom)
    monkeypatch.setattr("dartmpc.calibration.onplant.calibration_for", boom)


def test_cli_run_bad_controller_settings_exit_2_before_calibration(cli, monkeypatch):
    """static-obstacle sets Plan A's e1_offset: Plan B refuses it before any long work."""
    _no_long_work(monkeypatch)
    res = cli("run", "static-obstacle", "--controller", "plan-b", "--json")
    assert res.code == 2, res.stderr
    assert res.stdout == ""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "e1_offset" in lines[0] and "plan-b" in lines[0], res.stderr


def test_cli_sweep_checks_every_cell_settings_before_the_campaign(cli, monkeypatch, tmp_path):
    _no_long_work(monkeypatch)
    monkeypatch.setattr("dartmpc.experiments.campaign.execute_run",
                        lambda *a, **k: pytest.fail("a run started"))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: c\nscenario: static-obstacle\ntracks: [dart-short]\n"
                   "controllers: [plan-a, plan-b]\n")
    res = cli("sweep", str(cfg), "--json", "--workers", "1", "--out", str(tmp_path / "o"))
    assert res.code == 2, res.stderr
    assert res.stdout == ""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "plan-b" in lines[0] and "e1_offset" in lines[0], res.stderr
    assert not (tmp_path / "o" / "runs").exists()
