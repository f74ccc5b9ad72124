"""The README's result tables are the rendering of docs/results/readme_results.json."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rr():
    spec = importlib.util.spec_from_file_location("readme_results",
                                                  ROOT / "scripts" / "readme_results.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["readme_results"] = mod
    spec.loader.exec_module(mod)
    return mod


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
