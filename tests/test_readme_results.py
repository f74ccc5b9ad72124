"""The README's result tables are the rendering of docs/results/readme_results.json."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import load_repo_script

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rr():
    return load_repo_script("scripts/readme_results.py")


def test_readme_numbers_match_the_results_file(rr):
    """Every README table is its block's rendering of the stored data (a marker of a block
    not yet run is empty); every registered block has a marker."""
    results = json.loads(rr.RESULTS.read_text())
    blocks = rr.load_blocks()
    assert rr.check(rr.README.read_text(), results, blocks, require_all=False) == []
    assert set(rr.readme_segments(rr.README.read_text())) == set(blocks)


def test_check_catches_a_hand_edited_number(rr):
    results = json.loads(rr.RESULTS.read_text())
    blocks = rr.load_blocks()
    text = rr.README.read_text()
    key = next(k for k, v in rr.readme_segments(text).items() if any(c.isdigit() for c in v))
    seg = rr.readme_segments(text)[key]
    digit = next(c for c in seg if c.isdigit())
    edited = text.replace(seg, seg.replace(digit, str((int(digit) + 1) % 10), 1))
    assert any(key in p for p in rr.check(edited, results, blocks, require_all=False))
    # a stored table that is not its data's rendering is caught too
    bad = json.loads(json.dumps(results))
    bad["blocks"][key]["markdown"] += "| 1 |\n"
    assert any("not the rendering" in p for p in rr.check(text, bad, blocks, require_all=False))
    # a number typed into the marker of a block that was never run is caught
    missing = {"blocks": {k: v for k, v in results["blocks"].items() if k != key}}
    assert any(key in p for p in rr.check(text, missing, blocks, require_all=False))


def test_write_readme_replaces_only_marked_content(rr):
    text = "intro 1.0\n<!-- results:a -->\nold 2\n<!-- /results:a -->\ntail 3\n"
    out = rr.write_readme(text, {"blocks": {"a": {"markdown": "| x |\n|---|\n| 7 |\n"}}})
    assert out == "intro 1.0\n<!-- results:a -->\n| x |\n|---|\n| 7 |\n<!-- /results:a -->\ntail 3\n"


def test_readme_prose_quotes_no_measured_number(rr):
    """Outside the result blocks the README quotes only allowed numbers (settings, limits,
    versions); the sections in PENDING_SECTIONS are still being converted."""
    problems, _ = rr.check_prose(rr.README.read_text())
    assert problems == []


def test_prose_check_flags_a_hand_typed_number(rr):
    text = ("# T\n\nIntro with `--seed 3` and `dartmpc run lap --actuation-delay 0.05`, "
            "[a link](docs/x_2.png), seed 0 and t_a = 0.03 s.\n\n"
            "```bash\ndartmpc run lap --laps 2\n```\n"
            "<!-- results:a -->\n| 1.5 |\n<!-- /results:a -->\n")
    assert rr.check_prose(text) == ([], [])
    problems, _ = rr.check_prose(text + "\nThe lap took 38.4 s with 0 violations.\n")
    assert len(problems) == 1 and "38.4, 0" in problems[0] and "README.md:12" in problems[0]
    # a table typed by hand outside the markers is flagged as well
    problems, _ = rr.check_prose(text + "\n| mode | lap |\n|---|---|\n| full | 38.36 |\n")
    assert len(problems) == 1 and "38.36" in problems[0]
    # numbers that are parts of names are not numbers
    assert rr.check_prose("max |e1|, UTF-8, K_δ in 1/s, 2·10⁶ nodes, Plan B\n") == ([], [])


def test_prose_check_reports_pending_sections_as_notes(rr, monkeypatch):
    monkeypatch.setattr(rr, "PENDING_SECTIONS", ("Speed",))
    text = "# A\n\nok\n\n## Speed (bench)\n\n2.87 ms median\n"
    problems, notes = rr.check_prose(text)
    assert problems == [] and len(notes) == 1 and "2.87" in notes[0]
    # a pending section that has been converted must leave the list
    problems, _ = rr.check_prose("# A\n\n## Speed (bench)\n\nno numbers\n")
    assert len(problems) == 1 and "PENDING_SECTIONS" in problems[0]


def test_stale_blocks_are_those_of_another_fingerprint(rr):
    results = {"blocks": {"a": {"fingerprint": "f1"}, "b": {"fingerprint": "f2"}, "c": {}}}
    assert rr.stale_blocks(results, "f1") == ["b", "c"]


def test_expensive_block_is_reused_while_its_fingerprint_matches(rr, tmp_path):
    calls = []

    def run(ctx):
        calls.append(1)
        return {"n": len(calls)}

    def render(data):
        return f"| {data['n']} |\n"

    blocks = {"e": rr.Block("e", "t", "cmd", run, render, "x.py", expensive=True)}
    ctx = rr.Context(out=tmp_path)
    first = rr.run_blocks(blocks, ["e"], ctx, {})
    assert calls == [1] and first["blocks"]["e"]["fingerprint"] == first["provenance"][
        "fingerprint"]
    again = rr.run_blocks(blocks, ["e"], ctx, first)
    assert calls == [1] and again["blocks"]["e"]["data"] == {"n": 1}
    stale = json.loads(json.dumps(first))
    stale["blocks"]["e"]["fingerprint"] = "0" * 16
    rr.run_blocks(blocks, ["e"], ctx, stale)
    assert calls == [1, 1]
    rr.run_blocks(blocks, ["e"], ctx, first, force=True)
    assert calls == [1, 1, 1]


def test_a_failing_block_keeps_the_others_and_its_stored_entry(rr, tmp_path):
    """One block that raises does not lose the blocks run before it: each is handed to
    ``on_block`` as it finishes, the failing one is reported and keeps its stored entry."""
    def boom(ctx):
        raise RuntimeError("bench broke")

    blocks = {"a": rr.Block("a", "t", "cmd", lambda ctx: {"n": 1}, lambda d: f"| {d['n']} |\n"),
              "b": rr.Block("b", "t", "cmd", boom, lambda d: "| x |\n")}
    stored = {"blocks": {"b": {"data": {}, "markdown": "| old |\n", "fingerprint": "f0"}}}
    saved, failed = [], []
    out = rr.run_blocks(blocks, ["a", "b"], rr.Context(out=tmp_path), stored,
                        on_block=saved.append, failed=failed)
    assert failed == ["b"] and len(saved) == 1 and saved[0]["blocks"]["a"]["markdown"] == "| 1 |\n"
    assert out["blocks"]["b"]["markdown"] == "| old |\n"
    assert rr.stale_blocks(out, out["provenance"]["fingerprint"]) == ["b"]
    with pytest.raises(RuntimeError, match="bench broke"):
        rr.run_blocks(blocks, ["b"], rr.Context(out=tmp_path), stored)


def test_actuation_sweep_block_aggregates_seeds_and_names_where_auto_falls_short(rr):
    """The sweep table counts clean seeds per arm, and the lines under it say where each arm
    first fails and where auto is not clean although told the truth is."""
    sys.path.insert(0, str(ROOT / "scripts" / "readme_blocks"))
    import actuation

    def row(ta, lag, assumed, seed, clean):
        auto = assumed == "auto"
        return {"actuation_delay": ta, "steering_lag": lag, "assumed_actuation_delay": assumed,
                "assumed_steering_lag": assumed, "seed": seed, "status": "ok", "error": None,
                "finished": clean, "off_track": False, "clean": clean, "stop_reason": None,
                "lap_time_s": 38.3 + ta if clean else None,
                "boundary_violations": 0 if clean else 2,
                "t_a_abs_error_ms": 1.0 if auto else None,
                "K_delta_rel_error": 0.02 if auto else None,
                "bound_coverage": 0.9 + 0.05 * seed if auto else None}

    rows = []
    for ta in (0.0, 0.1, 0.15):
        for seed in (0, 1):
            rows += [row(ta, None, None, seed, ta < 0.15), row(ta, None, 0.03, seed, ta < 0.1),
                     row(ta, None, "auto", seed, ta < 0.15 and not (ta == 0.1 and seed == 1))]
    text = actuation.render_sweep({"default_K_delta": 11.0, "rows": rows})
    line = next(ln for ln in text.splitlines() if ln.startswith("| angle | 0.1 | 11 |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3] == "2/2 clean, 38.40 s"
    assert cells[4].startswith("0/2 clean; 2 not finished, 4 viol.")
    assert cells[5].startswith("1/2 clean") and cells[8] == "0.900"
    assert ("**told the truth** (angle measured): at K_δ = 11 1/s first not clean at "
            "t_a = 0.15 s.") in text
    assert "**preset** (angle measured): at K_δ = 11 1/s first not clean at t_a = 0.1 s." in text
    assert ("not clean where told the truth is" in text
            and "t_a 0.1 s / K_δ 11 1/s (angle)" in text)
    clean_auto = [r for r in rows if not (r["assumed_actuation_delay"] == "auto"
                                          and r["actuation_delay"] == 0.1)]
    text = actuation.render_sweep({"default_K_delta": 11.0, "rows": clean_auto})
    assert "auto is clean wherever told the truth is" in text
    # rows of another sensing are their own cases, named with it; no preset arm there: —
    yaw = [r | {"sensing": "yaw rate only"} for r in rows
           if r["assumed_actuation_delay"] != 0.03 and r["actuation_delay"] == 0.1]
    text = actuation.render_sweep({"default_K_delta": 11.0, "rows": clean_auto + yaw})
    line = next(ln for ln in text.splitlines() if ln.startswith("| yaw rate only | 0.1 |"))
    assert [c.strip() for c in line.strip("|").split("|")][4] == "—"
    assert "t_a 0.1 s / K_δ 11 1/s (yaw rate only)" in text


def test_render_redraws_the_stored_data_with_the_current_renderer(rr):
    """A changed table layout needs no rerun: ``rerender`` rebuilds every stored block's
    Markdown from its data (data and fingerprint kept), after which ``check`` agrees."""
    blocks = {"a": rr.Block("a", "t", "cmd", lambda ctx: None, lambda d: f"| {d['n']} | new |\n")}
    stored = {"blocks": {"a": {"data": {"n": 3}, "markdown": "| 3 |\n", "fingerprint": "f1"}}}
    text = "<!-- results:a -->\n| 3 |\n<!-- /results:a -->\n"
    assert any("not the rendering" in p for p in rr.check(text, stored, blocks))
    fresh = rr.rerender(stored, blocks)
    assert fresh["blocks"]["a"] == {"data": {"n": 3}, "markdown": "| 3 | new |\n",
                                    "fingerprint": "f1"}
    assert stored["blocks"]["a"]["markdown"] == "| 3 |\n"      # the input is not changed
    assert rr.check(rr.write_readme(text, fresh), fresh, blocks) == []


def test_commonroad_block_tables_seed_0_and_reports_the_other_seeds_under_it(rr):
    """The table holds seed 0; the runs of other seeds (tier cr_real_std_b_seeds) are counted
    under it, each one that is not clean named with where it stopped."""
    sys.path.insert(0, str(ROOT / "scripts" / "readme_blocks"))
    import vehicles

    def row(seed, clean, plant="commonroad-std:2"):
        return {"track": "Spielberg", "plant": plant, "controller": "plan-b",
                "compensation": "full", "seed": seed, "status": "ok", "error": None,
                "completed": clean, "off_track": not clean,
                "stop_reason": "completed" if clean else "off track",
                "lap_time_s": 143.3 + seed if clean else None, "sim_time_s": 125.9,
                "boundary_violations": 0 if clean else 1, "max_abs_e1_m": 0.4,
                "fallback_cycles": 0}

    text = vehicles.render_commonroad([row(0, True), row(1, True), row(2, False),
                                       row(1, True, "commonroad-std:2,steer_rate=0.8")])
    line = next(ln for ln in text.splitlines() if ln.startswith("| Spielberg | STD, 0.4"))
    assert "143.30 s, 0 violations" in line and "144.30" not in line
    assert "1 runs; with full compensation 1 of 1" in text
    assert ("Other seeds (1, 2; plan-b full, 3 runs): 2 of 3 completed the lap with 0 "
            "violations (lap 144.30-144.30 s): not clean Spielberg STD, 0.4 rad/s seed 2: "
            "**off track** at 125.9 s (1 violations).") in text
    assert "Other seeds" not in vehicles.render_commonroad([row(0, True)])
