"""`dartmpc animate`: a GIF of a run folder, frame count, and bad input -> exit 2."""

from __future__ import annotations

import shutil

import pytest
from matplotlib import animation
from PIL import Image


def test_animate_writes_a_gif_with_the_requested_frames(cli, short_run, tmp_path):
    out = tmp_path / "run.gif"
    res = cli("animate", str(short_run), "--out", str(out), "--max-frames", "12", "--json")
    assert res.code == 0, res.stderr
    info = res.json()
    assert set(info) == {"out", "frames"}
    assert info["out"] == str(out) and info["frames"] == 12
    with Image.open(out) as gif:
        assert gif.n_frames == 12
        first = gif.convert("RGB").tobytes()
        gif.seek(11)
        assert gif.convert("RGB").tobytes() != first   # the car moved


def test_animate_default_output_is_in_the_run_folder(cli, short_run, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(short_run, run)
    res = cli("animate", str(run), "--max-frames", "3")
    assert res.code == 0, res.stderr
    assert (run / "run.gif").stat().st_size > 0


@pytest.mark.parametrize("case, needle", [
    ("missing", "does not exist"),
    ("not-a-run", "not a run folder"),
    ("bad-ext", "unknown animation format"),
    ("unwritable", "cannot write"),
    ("no-replay", "no replay.npz"),
])
def test_animate_bad_input_exits_2_with_one_line(cli, short_run, tmp_path, case, needle):
    run, out = str(short_run), str(tmp_path / "a.gif")
    if case == "missing":
        run = str(tmp_path / "nope")
    elif case == "not-a-run":
        (tmp_path / "empty").mkdir()
        run = str(tmp_path / "empty")
    elif case == "bad-ext":
        out = str(tmp_path / "a.avi")
    elif case == "unwritable":
        out = str(tmp_path / "no" / "such" / "dir" / "a.gif")
    else:
        old = tmp_path / "old"
        shutil.copytree(short_run, old)
        (old / "replay.npz").unlink()
        run = str(old)
    res = cli("animate", run, "--out", out, "--json")
    assert res.code == 2
    assert res.stdout == ""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], res.stderr


@pytest.mark.skipif(animation.FFMpegWriter.isAvailable(), reason="ffmpeg is installed")
def test_mp4_without_ffmpeg_is_a_clear_error(cli, short_run, tmp_path):
    res = cli("animate", str(short_run), "--out", str(tmp_path / "a.mp4"))
    assert res.code == 2
    assert "ffmpeg" in res.stderr and (tmp_path / "a.mp4").exists() is False


def test_report_embeds_one_replay_per_experiment_and_reuses_it(short_run, tmp_path, monkeypatch):
    from types import SimpleNamespace

    from dartmpc.experiments import paper

    monkeypatch.setattr(paper, "REPORT_ANIMATION", {"max_frames": 4, "dpi": 40, "fps": 4.0})
    shutil.copytree(short_run, tmp_path / "runs" / "r-full")
    rows = [(SimpleNamespace(run_id="r-none", controller="plan-a", compensation="none"),
             {"status": "error"}),
            (SimpleNamespace(run_id="r-full", controller="plan-a", compensation="full"),
             {"status": "ok"})]
    gif, spec = paper.animate_experiment("demo", rows, tmp_path)
    assert gif == tmp_path / "figures" / "demo.gif" and spec.compensation == "full"
    with Image.open(gif) as im:
        assert im.n_frames == 4
    stamp = gif.stat().st_mtime_ns
    assert paper.animate_experiment("demo", rows, tmp_path)[0].stat().st_mtime_ns == stamp
    assert paper.animate_experiment("demo", rows[:1], tmp_path) is None
