"""Run folders never mix two runs; SIGINT / SIGTERM leave a marked partial run; sweep
workers die with their parent."""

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

from dartmpc.sim.run import run_scenario

QUICK = {"track": "dart-short", "controller": "pure-pursuit", "t_max": 2.0}


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_a_folder_never_mixes_two_runs(tmp_path):
    out = tmp_path / "run"
    box = tmp_path / "box.yaml"
    box.write_text("opponents: [{name: box, kind: obstacle, s: 300.0, e: 0.0}]\n")
    run_scenario(str(box), QUICK | {"seed": 1}, out_dir=out, progress=False)
    first = json.loads((out / "result.json").read_text())
    (out / "notes.txt").write_text("mine")
    res = run_scenario("lap", QUICK | {"seed": 2}, out_dir=out, progress=False)
    second = json.loads((out / "result.json").read_text())
    assert second["scenario"] == "lap" and second["config"]["seed"] == 2
    only_first = {Path(f).name for f in first["files"]} - {Path(f).name for f in second["files"]}
    assert only_first, "the obstacle run writes files a lap does not"
    kept = {p.name for p in out.iterdir()} - {"notes.txt", "result.json"}
    assert kept <= {Path(f).name for f in second["files"]}, "files of the older run are gone"
    assert (out / "notes.txt").read_text() == "mine", "files that are not a run's are kept"
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
    assert len(_rows(out / "trajectory.csv")) == round(res["sim_time_s"] * 100) + 1
    assert second["partial"] is False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_leaves_a_marked_partial_run(tmp_path, sig):
    sent = []

    def progress(t: float, _fraction: float) -> None:
        if t >= 1.0 and not sent:
            sent.append(t)
            os.kill(os.getpid(), sig)

    before = signal.getsignal(sig)   # SIG_IGN for SIGINT in a shell's background job
    res = run_scenario("lap", QUICK | {"t_max": 30.0}, out_dir=tmp_path, progress=progress)
    assert sent and res["partial"] is True and res["stop_reason"] == "interrupted"
    assert 1.0 <= res["sim_time_s"] < 3.5
    stored = json.loads((tmp_path / "result.json").read_text())
    assert stored["partial"] is True and stored["stop_reason"] == "interrupted"
    rows = _rows(tmp_path / "trajectory.csv")
    times = [float(r["time"]) for r in rows]   # every tick up to the stop, none cut off
    assert times == pytest.approx([k / 100 for k in range(len(rows))])
    assert res["sim_time_s"] - 0.0101 <= times[-1] <= res["sim_time_s"]
    assert signal.getsignal(sig) == before   # the run's handler is removed again


def test_sweep_workers_die_with_their_parent(tmp_path):
    psutil = pytest.importorskip("psutil")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({
        "name": "long", "tracks": ["dart-short"], "controllers": ["pure-pursuit"],
        "compensations": ["none"], "compute_delays": ["const:0.02"],
        "actuation_delays": [0.0], "seeds": [0, 1, 2, 3], "t_max": 600.0}))
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "dartmpc.cli", "sweep", str(cfg),
                             "--workers", "2", "--out", str(tmp_path / "out")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    kids: list = []
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(kids) < 2:
            kids = [k for k in parent.children() if "python" in k.name().lower()]
            time.sleep(0.2)
        assert len(kids) >= 2, "the sweep did not start its workers"
        proc.kill()
        proc.wait()
        _, alive = psutil.wait_procs(kids, timeout=20)
        assert not alive, f"workers outlived their parent: {[k.pid for k in alive]}"
    finally:
        if proc.poll() is None:
            proc.kill()
        for k in kids:   # never leave a worker behind, even when the test fails
            if k.is_running():
                k.kill()
