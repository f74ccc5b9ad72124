"""``dartmpc delay-bound``: JSON contract, plot, errors (exit 2, one line)."""

from __future__ import annotations

import pytest

from dartmpc.delay import METHODS

KEYS = {"miss_rate", "mean_overestimate_ms", "longest_miss_run", "mean_bound_ms"}


def test_json_all_methods(cli, shared_data):
    f = shared_data / "reference-traces" / "times_500.txt"
    r = cli("delay-bound", str(f), "--json")
    assert r.code == 0, r.stderr
    out = r.json()
    assert out["trace"] == str(f) and out["n"] == 500
    assert set(out["methods"]) == set(METHODS)
    for scores in out["methods"].values():
        assert KEYS <= set(scores)
    assert 0.12 <= out["methods"]["influence"]["miss_rate"] <= 0.13
    assert out["methods"]["fixed"]["miss_rate"] == 0.0


def test_beta_and_plot(cli, shared_data, tmp_path):
    f = shared_data / "reference-traces" / "racingA_lap.csv"
    png = tmp_path / "b.png"
    lo = cli("delay-bound", str(f), "--method", "influence", "--json").json()
    hi = cli("delay-bound", str(f), "--method", "influence", "--beta", "5", "--plot", str(png),
             "--json").json()
    assert hi["methods"]["influence"]["miss_rate"] < lo["methods"]["influence"]["miss_rate"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_human_table_goes_to_stderr(cli, tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("\n".join(["0.05", "0.06"] * 20))
    r = cli("delay-bound", str(f))
    assert r.code == 0 and r.stdout == ""
    assert "window-max" in r.stderr


@pytest.mark.parametrize("args,fragment", [
    (("/no/such/trace.csv",), "no such file"),
    (("{bad}",), "row 2"),
    (("{good}", "--method", "nope"), "unknown delay-bound method"),
    (("{good}", "--beta", "-1"), "beta"),
    (("{good}", "--column", "3"), "out of range"),
])
def test_bad_input_exits_2_with_one_line(cli, tmp_path, args, fragment):
    (tmp_path / "bad.csv").write_text("0.1\nx\n")
    (tmp_path / "good.csv").write_text("0.1\n0.2\n")
    args = [a.format(bad=tmp_path / "bad.csv", good=tmp_path / "good.csv") for a in args]
    r = cli("delay-bound", *args)
    assert r.code == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr


def test_typer_option_error_exits_2(cli):
    assert cli("delay-bound", "x.csv", "--beta", "abc").code == 2
